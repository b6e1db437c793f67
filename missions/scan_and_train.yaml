mission: scan_and_train
description: >
  The POGS scene model end to end in the simulator: the wrist camera scans the scene
  (stereo depth, poses from kinematics, simulated detector masks), then one job trains
  the splat with colour-and-texture teacher features, fits the grouping field to the
  masks, clusters the Gaussians into objects with automatic frames and labels, and a
  language query picks one. The run directory gets the model (model/), a picture
  (model/scene.png: captured | rendered | objects) and metrics.json (held-out PSNR,
  adjusted Rand index and query accuracy against the simulator's truth).
params:
  scene: iron_shelf
  views: 24
  steps: 400          # iron_shelf held-out PSNR: 25.7-26.5 dB at 300, 26.2 at 400 (noisy masks)
  query: the clothes iron
  miss_rate: 0.0     # simulated detector errors: masks missed,
  edge_px: 0         # edges eroded (-) or dilated (+),
  merge_rate: 0.0    # touching masks merged
  encoder: colour_texture  # teacher features: colour_texture, rgb (the paper's "No DINO"), dinov2
world: {backend: sim, scene: "${scene}"}
executive: {rate_hz: 20, max_duration_s: 900}
tree:
  sequence:
    name: main
    children:
      - gripper: {name: open, action: open}
      - move_joints: {name: home, pose: home}
      - scan:
          name: scan
          n_views: "${views}"
          masks: sim_detector
          mask_miss_rate: "${miss_rate}"
          mask_edge_px: "${edge_px}"
          mask_merge_rate: "${merge_rate}"
          dataset: "{dataset}"
      - move_joints: {name: back_home, pose: home}
      - train:
          name: train
          dataset: "{dataset}"
          steps: "${steps}"
          encoder: "${encoder}"
          model: "{model}"
      - query: {name: find, text: "${query}", result: "{target}"}
      - log: {message: "'${query}' is {target.name} (score {target.score}); model in {model}"}
