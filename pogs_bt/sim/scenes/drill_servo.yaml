scene: drill_servo
description: "POGS tool servoing: hold the drill's tip over the ArUco marker while it moves."
table: {size: [0.8, 0.9], centre: [-0.55, 0.0], height: 0.0}
objects:
  - {label: drill, mesh: drill, pose: {xyz: [-0.5, 0.15], yaw: 1.57}}
  - {label: platform, mesh: aruco_platform, pose: {xyz: [-0.6, -0.2], yaw: 0.0}, movable: false}
