# CARMEN logs (../shared/datasets/*.clf.gz) read as GMapping reads them: odometry from the pose
# fields of each FLASER line, readings above 80 m dropped. The MIT CSAIL log seems to lag about
# 0.1 s between laser and odometry (datasets/README.md): input_opts=mit_csail sets
# time_offset=-0.1 (the pose of scan t is the odometry 0.1 s earlier), as measured there.
format: carmen
time_offset: 0.0
carmen:
  max_range: 80.0
  odometry: flaser
  laser_profile: sick_lms
  out_of_order: error
