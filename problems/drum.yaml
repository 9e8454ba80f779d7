# A drum (cylinder) lying along world x: only its upper, sensor-facing side is seen.
name: drum
description: Cylinder r = 7 cm, 0.34 m long, lying along x on the table.
scene:
  part:
    kind: cylinder
    radius: 0.07
    length: 0.34               # the far end within the tilted tool's reach (x <= 0.59 m)
    axis: x
    pose: {xyz: [0.42, 0.0, 0.3]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.35]
coverage:
  max_surface_tilt: 50       # the upper part of the drum; lower on its sides the gun nears the table
spray:
  # wrist 3 turns with the drum's curvature: its acceleration (3 rad/s^2) binds above ~0.13 m/s;
  # paint slower with proportionally less flow (~50 um film)
  paint_speed: 0.12
  film_rate: 198.0
scan:
  crop_box: {min: [0.17, -0.15, 0.28], max: [0.67, 0.15, 0.5]}
