# A drum (cylinder) lying along world x, scanned from straight above so both flanks are seen
# down to ~84 deg from the top; its underside (facing the table) is never seen nor painted.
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
    # overhead: a sensor off to one side sees that flank only (from [0.42, -0.55, 1.05] the +y
    # flank ends 46 deg from the top), and the path can only paint what the scan saw
    position: [0.42, 0.0, 1.05]
    look_at: [0.42, 0.0, 0.35]
coverage:
  # strokes along the drum at equal arc length over the flanks down to 85 deg from the top: the
  # outermost (~80 deg) keeps the nozzle ~12 cm above the table and its spray reaches past 85 deg
  max_surface_tilt: 85
spray:
  # wrist 3 turns with the drum's curvature: its acceleration (3 rad/s^2) binds above ~0.13 m/s;
  # paint slower with proportionally less flow (~50 um film)
  paint_speed: 0.12
  film_rate: 198.0
scan:
  crop_box: {min: [0.17, -0.15, 0.28], max: [0.67, 0.15, 0.5]}
