# A doubly curved, hood-like dome: z = t + c (1 - (2x/sx)^2) (1 - (2y/sy)^2) over a flat bottom.
# Its long side runs across the robot (world y), so the rim slopes stay within the UR5's
# tool-down reach from x = 0.3 to 0.65 m.
name: hood
description: Hood-like dome 0.35 x 0.42 m, crown 5 cm over a 2 cm rim.
scene:
  part:
    kind: hood
    size: [0.35, 0.42]
    crown: 0.05
    thickness: 0.02
    pose: {xyz: [0.48, 0.0, 0.3]}
  sensor:
    position: [0.48, -0.55, 1.05]
    look_at: [0.48, 0.0, 0.35]
scan:
  crop_box: {min: [0.23, -0.25, 0.28], max: [0.73, 0.25, 0.5]}
spray:
  # the curved first stroke near the robot binds the base joint's acceleration above ~0.12 m/s
  # (3 rad/s^2, robots/ur5/limits.yaml): paint slower with proportionally less flow (~50 um film)
  paint_speed: 0.11
  film_rate: 182.0
