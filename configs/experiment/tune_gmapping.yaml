# @package _global_
# slam-ann-evaluate experiment: tune GMapping's parameters against MapScore with Optuna.
#   pip install "slam-ann[tune]"
#   slam-ann-evaluate -m experiment=tune_gmapping input=<bag> gt=<gt_map.yaml|world> out=runs/tune
# Each Optuna trial is one evaluate job (its own folder, its report.json); the objective is the
# mean overall MapScore of the without_corrector condition over `trials` SLAM trials (seeds
# seed..seed+K-1: the same for every parameter set, so sets are compared on equal noise).
# Add corrector=<model.onnx> objective_condition=with_corrector to tune with the corrector, or
# objective=ate hydra.sweeper.direction=minimize to tune for the trajectory instead.
# Results: <out>/optimization_results.yaml (best parameters and value), <out>/summary.md.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe
trials: 3              # SLAM trials per parameter set (the objective is their mean)
objective: mapscore
objective_condition: without_corrector
progress: false
previews: false
tensorboard: false
hydra:
  mode: MULTIRUN
  sweeper:
    direction: maximize     # MapScore; use minimize with objective=ate
    study_name: tune_gmapping
    storage: null           # e.g. sqlite:///tune.db to resume or share a study
    n_trials: 40
    n_jobs: 1
    sampler:
      seed: 0
    params:
      # GMapping's tuning knobs (names as in configs/slam/*.yaml), ranges around the Turtlebot3
      # / GMapping defaults.
      slam.particles: range(10, 60, step=10)   # the Optuna sweeper includes the end: 10..60
      slam.srr: interval(0.01, 0.3)
      slam.srt: interval(0.01, 0.4)
      slam.str: interval(0.01, 0.3)
      slam.stt: interval(0.01, 0.4)
      slam.sigma: interval(0.01, 0.2)
      slam.lsigma: interval(0.02, 0.3)
      slam.minimum_score: interval(0.0, 100.0)
      slam.linear_update: interval(0.1, 1.0)
      slam.angular_update: interval(0.05, 0.5)
