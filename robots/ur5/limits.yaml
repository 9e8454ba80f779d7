# UR5 (CB3) joint velocity and acceleration limits used for time parameterization.
#   velocity [rad/s]: UR5 User Manual (CB3), technical specifications: 180 deg/s on all joints.
#   acceleration [rad/s^2]: Universal Robots publishes no joint acceleration limits (the ROS
#     ur_description joint_limits.yaml has has_acceleration_limits: false). Our choice, 3.0 rad/s^2,
#     is about twice URScript's default movej acceleration (a = 1.4 rad/s^2, URScript manual)
#     and far below what the controller accepts, so TOPP-RA trajectories stay gentle on the
#     arm and the gun. Scale it per problem with limits.acceleration_scale.
# Optional per joint: lower / upper [rad] to narrow the URDF position limits.
joints:
  shoulder_pan_joint:  {velocity: 3.14159265, acceleration: 3.0}
  shoulder_lift_joint: {velocity: 3.14159265, acceleration: 3.0}
  elbow_joint:         {velocity: 3.14159265, acceleration: 3.0}
  wrist_1_joint:       {velocity: 3.14159265, acceleration: 3.0}
  wrist_2_joint:       {velocity: 3.14159265, acceleration: 3.0}
  wrist_3_joint:       {velocity: 3.14159265, acceleration: 3.0}
