# A real Kinect frame from PCL (test/milk_cartoon_all_small_clorox.pcd): a table with a milk
# carton, a detergent bottle and a third object, 640 x 480 organized, NaN holes, in the camera's
# optical frame (x right, y down, z forward), metres. The table plane of the frame (RANSAC) puts
# the camera 0.464 m above it, looking down 34.75 deg; placed across the table from the arm. The
# crop box keeps the three objects in front of the arm (the frame also sees the far end of a
# longer table).
name: real_kinect_scene
description: Three objects on a table, one Kinect frame (PCL test data), camera frame.
scene:
  sensor: {position: [1.0, 0.0, 0.764], look_at: [0.45, 0.0, 0.3]}
scan:
  source: file
  file: ../../../shared/data/pcl_milk_clorox_kinect_scene.pcd
  transform: {xyz: [1.0, 0.0, 0.764], rpy: [0.0, 34.75, 180.0], axes: optical}
  crop_box: {min: [0.15, -0.35, 0.25], max: [0.75, 0.35, 0.7]}
