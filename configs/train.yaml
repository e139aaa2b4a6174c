# slam-ann-train: fit the range corrector (Jamaludin et al. 2023) on a calibration table.
#   slam-ann-train data.path=<calibration.csv> model.hidden=20 optim=lm seed=0 out=<dir>
#   slam-ann-train -m data.path=<csv> model.hidden='range(5,65,5)' hydra/launcher=joblib out=<dir>
#   slam-ann-train data.path=<csv> sweep=width out=<dir>        (the same sweep, from a file)
# Schema: training/config.py (TrainConfig); every key below is documented there.
defaults:
  - train_schema
  - run_dir: default
  - data: calibration
  - model: corrector
  - optim: lm
  - trainer: default
  - sweep: null
  - _self_

seed: 0
device: cpu          # tiny net + float64 LM: a GPU does not pay off (cuda / auto also work)
skip_finished: true  # a finished run (same config and data) is not redone: re-run a sweep freely
out: outputs/train/${now:%Y-%m-%d_%H-%M-%S}

hydra:
  job:
    config:
      override_dirname:
        # run_dir/default's list plus the keys that only schedule or select a sweep.
        exclude_keys: [out, data.path, data.heldout_path, input, gt, corrector, checkpoint,
                       device, sweep, trainer, trainer.threads, trainer.progress, skip_finished]
  callbacks:
    sweep_summary:
      # At the end of a multirun: summary.csv/.md/.json, mse_vs_hidden.png, best.ckpt.
      _target_: slam_ann_training.callbacks.SweepSummaryCallback
