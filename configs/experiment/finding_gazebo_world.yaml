# @package _global_
# slam-ann-pipeline experiment: the paper's first finding (Jamaludin et al. 2023, simulation).
#   slam-ann-pipeline experiment=finding_gazebo_world out=runs/finding_gazebo_world
# The Gazebo laser (unbiased 1 cm noise, no dropouts) in turtlebot3_world: the corrector has no
# systematic error to remove, so with and without it should score the same within noise, and
# both at least 0.99 overall. benchmarks/findings.py runs this and checks it.
defaults:
  - override /sensor: gazebo
  - override /world: turtlebot3_world
trials: 10
slam:
  particles: 30
