# A VW Beetle body shell (Ivan Sutherland's 1972 measurements; common-3d-test-models), an open
# mesh, y up and 0.89 long along z in model units: scaled to 0.45 m long, turned z up, on the table.
name: real_beetle
description: Car body shell, 0.45 m long, on the table in front of the arm.
scene:
  part:
    kind: mesh
    file: ../../../shared/data/beetle_car_body.obj
    scale: 0.5
    pose: {xyz: [0.45, 0.0, 0.3], rpy: [90.0, 0.0, 0.0]}
  sensor: {position: [0.45, -0.6, 1.0], look_at: [0.45, 0.0, 0.38]}
