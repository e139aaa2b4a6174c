# @package _global_
# slam-ann-pipeline experiment: the paper's second finding (a real, biased LDS-01 unit).
#   slam-ann-pipeline experiment=finding_lds01_corridor out=runs/finding_lds01_corridor
# The lds01 profile (a few cm of smooth range bias per unit) on the 110 m corridor_loop, where
# odometry drifts metres before the loop closes: the corrector should raise the occupied-cell
# MapScore and the loop-closure count. This is the pipeline's default, spelt out.
# benchmarks/findings.py runs this and checks it.
defaults:
  - override /sensor: lds01
  - override /world: corridor_loop
trials: 10
slam:
  particles: 30
