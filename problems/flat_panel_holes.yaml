# A flat panel with two circular through-holes: the table shows through them in the raw scan.
name: flat_panel_holes
description: Flat 0.4 x 0.3 x 0.02 m panel with holes of 8 cm and 5 cm diameter.
scene:
  part:
    kind: flat_panel
    size: [0.4, 0.3]
    thickness: 0.02
    holes:                    # (x, y, radius) in the panel frame [m]
      - [0.06, 0.0, 0.04]
      - [-0.1, 0.06, 0.025]
    pose: {xyz: [0.42, 0.0, 0.3]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.32]
scan:
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
