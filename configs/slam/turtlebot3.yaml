# The Turtlebot3 package's GMapping tuning for the LDS-01 (turtlebot3_slam/config/
# gmapping_params.yaml): maxUrange 3.0, minimumScore 50, srt = stt = 0.2, angularUpdate 0.2,
# temporalUpdate 0.5, particles 100 there -- 30 here, as the paper ran (Jamaludin et al. 2023).
defaults:
  - gmapping
  - _self_
particles: 30
max_range: 3.5
max_urange: 3.0
minimum_score: 50.0
srr: 0.1
srt: 0.2
str: 0.1
stt: 0.2
linear_update: 1.0
angular_update: 0.2
temporal_update: 0.5
map_margin: 2.0
