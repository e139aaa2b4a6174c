# A bag recorded on a real Turtlebot3 (ros2 bag record /scan /odom /tf /tf_static). Some LDS
# firmware and drivers publish inf or NaN for "no return": store those as 0.0 (invalid) instead
# of refusing the bag. No ground truth on a real robot.
format: auto
topics:
  scan: /scan
  odom: /odom
  ground_truth: null
  tf: true
  base_frame: base_footprint
  odom_frame: odom
  world_frame: map
nonfinite: invalid
time_offset: auto   # estimated from the bag (slam_ann.sync.lag); a number turns it off
laser_profile: lds01
