# The Utah teapot (Martin Newell's measurements; common-3d-test-models), y up in model units,
# 6.4 x 3.2 x 4.0: scaled to 0.32 m long, turned z up, standing on the table.
name: real_teapot
description: Utah teapot, 0.32 m long, on the table in front of the arm.
scene:
  part:
    kind: mesh
    file: ../../../shared/data/teapot.obj
    scale: 0.05
    pose: {xyz: [0.4, 0.0, 0.3], rpy: [90.0, 0.0, 0.0]}
  sensor: {position: [0.45, -0.6, 1.0], look_at: [0.45, 0.0, 0.38]}
