# CARMEN logs (*.clf, *.clf.gz) read as GMapping reads them: odometry from the pose
# fields of each FLASER line, readings above 80 m dropped. The laser-odometry lag is estimated from
# the log (time_offset: auto, slam_ann.sync.lag): on the MIT CSAIL log -0.128 s (the pose of scan t is
# the odometry 0.128 s earlier; the dataset's documentation says "about 0.1 s"); a number
# turns estimation off. Its tunables are input_opts.lag (schema defaults, see default.yaml).
format: carmen
time_offset: auto
carmen:
  max_range: 80.0
  odometry: flaser
  laser_profile: sick_lms
  out_of_order: error
