scene: shoe_rack
description: "POGS task: put the shoe in the shoe rack (an open box). A jigsaw is a distractor."
table: {size: [0.8, 0.9], centre: [-0.55, 0.0], height: 0.0}
objects:
  - {label: shoe, mesh: shoe, pose: {xyz: [-0.5, 0.15], yaw: 0.5}}
  - {label: shoe rack, mesh: shoerack, pose: {xyz: [-0.62, -0.24], yaw: 0.0}, movable: false}
  - {label: jigsaw, mesh: jigsaw, pose: {xyz: [-0.7, 0.25], yaw: -0.6}}
