scene: iron_shelf
description: "POGS task: put the clothes iron on the shelf. A jigsaw is a distractor."
table: {size: [0.8, 0.9], centre: [-0.55, 0.0], height: 0.0}
objects:
  - {label: clothes iron, mesh: clothes_iron, pose: {xyz: [-0.5, 0.12], yaw: -0.4}}
  - {label: shelf, mesh: shelf, pose: {xyz: [-0.62, -0.24], yaw: 0.0}, movable: false}
  - {label: jigsaw, mesh: jigsaw, pose: {xyz: [-0.68, 0.27], yaw: 0.8}}
