mission: scan_demo
description: >
  The wrist camera scans the iron_shelf scene from a hemisphere of views (planned,
  ordered, unreachable ones dropped), each frame with SGBM stereo depth and its pose
  from forward kinematics; the depth is fused into a cloud (table plane by RANSAC,
  floaters removed) and saved as a splat dataset (transforms.json, images, depths,
  points.ply) in the run directory. Then `pogs-bt splat train RUN/scan -o model`.
params:
  views: 20
world: {backend: sim, scene: iron_shelf}
executive: {rate_hz: 20, max_duration_s: 600}
tree:
  sequence:
    name: main
    children:
      - gripper: {name: open, action: open}
      - move_joints: {name: home, pose: home}
      - scan: {name: scan, n_views: "${views}", dataset: "{dataset}"}
      - move_joints: {name: back_home, pose: home}
      - log: {message: "dataset written to {dataset}"}
