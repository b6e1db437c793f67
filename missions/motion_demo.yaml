mission: motion_demo
description: >
  The simulated UR5e moves through named poses and straight-line approach and
  lift moves with the gripper, all timed by ruckig and checked against the
  safety limits before anything moves. A retry shows a rejected move (below the
  table keep-out plane) failing cleanly, without the arm moving.
params:
  down: [0.0, 0.0, -0.15]
  up: [0.0, 0.0, 0.15]
world: {backend: sim}
robot:
  model: ur5e
  speed_scale: 0.8
  named_poses:
    home: [0.0, -1.9, 1.9, -1.571, -1.571, 0.0]
    observe: [0.0, -1.4, 1.2, -1.371, -1.571, 0.0]
    left: [0.8, -1.6, 1.7, -1.671, -1.571, 0.8]
  safety:
    max_tcp_speed: 0.5
    table_z: 0.0
executive: {rate_hz: 50, max_duration_s: 120}
tree:
  sequence:
    name: main
    children:
      - move_joints: {name: to_home, pose: home}
      - gripper: {name: open, action: open}
      - move_joints: {name: to_observe, pose: observe}
      - move_to_pose: {name: approach, xyz: "${down}", relative: true, mode: linear, speed_scale: 0.4}
      - gripper: {name: close, action: close}
      - move_to_pose: {name: lift, xyz: "${up}", relative: true, mode: linear}
      - gripper: {name: release, action: open}
      - move_joints: {name: to_left, pose: left}
      - inverter:
          name: rejected_as_expected
          child:
            move_to_pose: {name: into_table, xyz: [0, 0, -0.6], relative: true, mode: linear}
      - move_to_pose: {name: sideways, xyz: [0.0, 0.1, 0.0], relative: true, frame: base, mode: linear}
      - move_joints: {name: back_home, pose: home}
