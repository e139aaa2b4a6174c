# GMapping tuned for a Turtlebot3 with an LDS-01 (3.5 m range, 5 Hz) in the small indoor worlds of
# the paper: the Turtlebot3 package's values (turtlebot3.yaml) with scans processed every 0.3 m /
# 0.1 rad of motion and no time-based updates. Why: at 3.5 m range, 1.0 m between processed scans
# leaves little overlap, and re-processing a scan every 0.5 s while the robot turns in place or
# stands repeats the same weight update (particle depletion). Measured on simulated
# turtlebot3_world runs (seeds 1-3, gazebo sensor): ATE 2-3 cm here vs 4-8 cm with turtlebot3.yaml.
defaults:
  - turtlebot3
  - _self_
max_urange: 3.5
minimum_score: 0.0
linear_update: 0.3
angular_update: 0.1
temporal_update: -1.0
# A 3.5 m lidar explores corridors whose walls ahead are not mapped yet: GMapping's miss rule then
# pulls every match back toward the mapped part and corridors come out short; beams ending in
# never-observed space are left out instead (slam_ann.rbpf.config.UnseenEndpoints; docs/accuracy.md).
unseen_endpoints: skip
# In a corridor with nothing along its axis the score is flat there, and GMapping's climb follows
# whatever tiny differences the map's incompleteness leaves; weighing the motion model in keeps
# such a direction where the motion model put the particle (GMappingConfig.motion_prior).
motion_prior: 1.0

