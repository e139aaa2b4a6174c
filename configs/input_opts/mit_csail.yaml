# The MIT CSAIL log (../shared/datasets/mit-csail.clf.gz) as GMapping reads it (as carmen.yaml),
# with its laser-odometry lag undone: the pose of scan t is the odometry 0.1 s earlier.
# datasets/README.md found the heading fit improve from 3.7 to 2.6 degrees with that shift; here it
# took the RBPF's ATE over seeds 0-4 from 0.16 m with one seed diverging (2.0 m) to 0.11 m, none
# above 0.14 m (benchmarks/csail.py, before the match-field fixes).
# Kept as a pinned number for the older figures measured with it. input_opts=carmen (time_offset:
# auto, the default) estimates -0.127 s on this log, the same lag to within 0.03 s, and gives ATE
# 0.106 m mean over seeds 0-4 (none above 0.151 m; benchmarks/parity.py): use auto.
format: carmen
time_offset: -0.1
carmen:
  max_range: 80.0
  odometry: flaser
  laser_profile: sick_lms
  out_of_order: error
