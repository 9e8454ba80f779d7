# A flat panel: the simplest part; its top (2 cm above the table) must survive table removal.
name: flat_panel
description: Flat 0.4 x 0.3 x 0.02 m panel on the table.
scene:
  part:
    kind: flat_panel
    size: [0.4, 0.3]
    thickness: 0.02
    pose: {xyz: [0.42, 0.0, 0.3]}
  sensor:
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.32]
scan:
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
