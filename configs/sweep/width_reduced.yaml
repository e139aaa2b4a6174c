# @package _global_
# A quick sweep for smoke tests and small tables: three widths.
#   slam-ann-train data.path=<csv> sweep=width_reduced out=runs/width_small
defaults:
  - override /hydra/launcher: joblib
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model.hidden: 5,10,20
