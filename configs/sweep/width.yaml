# @package _global_
# The paper's width sweep: H = 5, 10, ..., 60 (Hydra's range excludes its end, hence 65), run
# in parallel by the joblib launcher (one job per core, one torch thread per job).
#   slam-ann-train data.path=<csv> sweep=width out=runs/width
defaults:
  - override /hydra/launcher: joblib
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.hidden: range(5,65,5)
