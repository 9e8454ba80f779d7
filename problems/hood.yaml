# A doubly curved, hood-like dome: z = t + c (1 - (2x/sx)^2) (1 - (2y/sy)^2) over a flat bottom.
name: hood
description: Hood-like dome 0.45 x 0.35 m, crown 8 cm over a 2 cm rim.
scene:
  part:
    kind: hood
    size: [0.45, 0.35]
    crown: 0.08
    thickness: 0.02
    pose: {xyz: [0.42, 0.0, 0.3]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.35]
scan:
  crop_box: {min: [0.17, -0.22, 0.28], max: [0.67, 0.22, 0.5]}
