# A real Kinect scan from PCL (test/milk.pcd): one view of a milk carton, segmented, in the
# camera's optical frame (x right, y down, z forward), metres. The camera looked down 34.75 deg
# from 0.464 m above the table (both from the table plane of the same camera's scene scan,
# kinect_scene.yaml); placed here across the table from the arm, looking back at it.
name: real_kinect_milk
description: Milk carton, one Kinect view (PCL test data), camera frame.
scene:
  sensor: {position: [1.0, 0.0, 0.764], look_at: [0.45, 0.0, 0.3]}
scan:
  source: file
  file: ../../../shared/data/pcl_milk_kinect.pcd
  transform: {xyz: [1.0, 0.0, 0.764], rpy: [0.0, 34.75, 180.0], axes: optical}
