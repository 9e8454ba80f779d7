# A mechanical rocker arm (INRIA; common-3d-test-models), watertight, 0.30 x 0.52 x 1.0 model
# units: scaled to 0.35 m long and laid on its flat side (the long axis along world x).
name: real_rocker_arm
description: Rocker arm casting, 0.35 m long, lying on the table.
scene:
  part:
    kind: mesh
    file: ../../../shared/data/rocker_arm.obj
    scale: 0.35
    pose: {xyz: [0.45, 0.0, 0.3], rpy: [0.0, 90.0, 0.0]}
  sensor: {position: [0.45, -0.6, 1.0], look_at: [0.45, 0.0, 0.35]}
