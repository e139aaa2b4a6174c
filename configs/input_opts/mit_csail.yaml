# The MIT CSAIL log (mit-csail.clf.gz) as GMapping reads it (as carmen.yaml), with its
# laser-odometry lag pinned: the pose of scan t is the odometry 0.1 s earlier (the dataset's
# documentation finds its heading fit best with that shift). input_opts=carmen (time_offset: auto,
# the default) estimates -0.127 s on this log, the same lag to within 0.03 s: prefer auto; this
# option pins the lag for comparisons that must not depend on the estimate.
format: carmen
time_offset: -0.1
carmen:
  max_range: 80.0
  odometry: flaser
  laser_profile: sick_lms
  out_of_order: error
