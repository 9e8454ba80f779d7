# A "real" scan read from a file. The file is NOT a measurement: problems/scans/make_scan.py made it
# with our own simulator (the default sine panel, seed 7, a coarser 0.3-deg lidar), saved as an
# organized (H, W, 3) float32 NPY in the sensor frame with NaN for no-return. The part is treated as
# unknown (no scene.part), so no truth metrics are computed.
name: real_scan
description: Organized lidar frame from a file, sensor frame, unknown part.
scene:
  sensor:                     # the pose the frame was taken from (file_frame: sensor)
    position: [0.42, -0.55, 1.05]
    look_at: [0.42, 0.0, 0.33]
    fov_deg: [50.0, 40.0]
    resolution_deg: [0.3, 0.3]
    range: [0.1, 1.2]          # the floor behind the table is farther: no return (NaN)
    noise_std: 0.002
scan:
  source: file
  file: scans/sine_panel_frame.npy
  file_frame: sensor
  seed: 0
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
  voxel_size: 0.005
coverage:
  # the frame sees the panel's front wall obliquely: the estimated normals along that edge are
  # bent by up to ~50 deg, which put the outermost stroke's gun out of reach; the panel itself
  # slopes at most ~17 deg, so points tilted more than 45 deg stay out of the footprint
  max_surface_tilt: 45
  direction: 90              # strokes along the crests (world y), as in default.yaml: across them the TCP nearly stalls over the troughs while the axis turns
