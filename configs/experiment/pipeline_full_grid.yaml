# @package _global_
# slam-ann-pipeline experiment: the paper's full width sweep, H = 5, 10, ..., 60.
#   slam-ann-pipeline experiment=pipeline_full_grid out=runs/full
widths: [5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60]
n_jobs: 2              # two widths at a time (2 cores); each job one torch thread
