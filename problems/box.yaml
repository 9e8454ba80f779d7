# A box turned 15 deg about z: a flat top, sharp edges and vertical faces.
name: box
description: Box 0.3 x 0.2 x 0.12 m, yawed 15 deg.
scene:
  part:
    kind: box
    size: [0.3, 0.2, 0.12]
    pose: {xyz: [0.42, 0.0, 0.3], rpy: [0.0, 0.0, 15.0]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.36]
scan:
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
