scene: jigsaw_shelf
description: "POGS task: put the jigsaw on the shelf. A shoe is a distractor."
table: {size: [0.8, 0.9], centre: [-0.55, 0.0], height: 0.0}
objects:
  - {label: jigsaw, mesh: jigsaw, pose: {xyz: [-0.55, 0.12], yaw: 0.3}}
  - {label: shelf, mesh: shelf, pose: {xyz: [-0.62, -0.24], yaw: 0.0}, movable: false}
  - {label: shoe, mesh: shoe, pose: {xyz: [-0.78, 0.22], yaw: 0.2}}
