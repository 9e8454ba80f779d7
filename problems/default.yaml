# The reference system's mock part: a sine-curved panel (top z = A sin(B x) over its base),
# in front of the UR5 on the table, scanned by a fixed lidar above and to the side.
name: default
description: Sine-curved panel (A = 2.5 cm, B = 12 rad/m), 0.4 x 0.3 m, scanned by a simulated lidar.
scene:
  part:
    kind: sine_panel
    size: [0.4, 0.3]
    # troughs curve with radius 1/(A B^2) = 0.28 m, well beyond the 0.15 m standoff, so the
    # nozzle never passes the centre of curvature
    amplitude: 0.025
    frequency: 12.0
    thickness: 0.03          # lowest point of the top 3 cm above the table; crests at 8 cm
    pose: {xyz: [0.42, 0.0, 0.3]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.33]
    fov_deg: [60.0, 45.0]
    resolution_deg: [0.12, 0.12]
    range: [0.1, 5.0]
    noise_std: 0.002
scan:
  source: simulated
  seed: 0
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
  voxel_size: 0.005
coverage:
  direction: 90              # strokes along the crests (world y): the spray spot then moves at the paint speed
