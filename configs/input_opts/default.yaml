# How logs are read (slam_ann.io.config.InputConfig). Defaults: the topics `slam-ann-simulate`
# records, which are also what a real Turtlebot3 publishes (/scan in base_scan, /odom from odom to
# base_footprint, its mount on /tf_static).
format: auto            # auto | ros2 | ros1 | carmen (auto: by path)
topics:
  scan: /scan
  odom: /odom           # or /tf: take the odom -> base_footprint transform
  ground_truth: /ground_truth   # skipped when the bag has no such topic; null to ignore it
  tf: true              # read the laser mount from /tf_static
  base_frame: base_footprint
  odom_frame: odom
  world_frame: map
nonfinite: error        # error | invalid (NaN/inf/negative ranges -> 0.0, as the LDS-01 driver)
time_offset: 0.0        # s, odometry lag: scan t gets the odometry at stamps[t] + time_offset
laser_profile: null     # null: the profile the bag recorded, else "unknown"
carmen:
  max_range: 80.0       # m; GMapping's maxrange for the classic logs (81.91 m = no return)
  odometry: flaser      # flaser (pose fields of each laser line, as GMapping) | odom (ODOM lines)
  laser_profile: sick_lms
  out_of_order: error   # error | drop laser lines whose timestamp goes back
