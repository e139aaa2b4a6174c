# Lightning trainer and logging (training/config.py TrainerConfig). The per-epoch overhead is kept
# small: no per-epoch checkpoints, no model summary, our own sparse progress line.
threads: null            # torch threads; null: torch default in a single run, 1 per sweep job
tensorboard: true        # <run>/tensorboard: scalars, figures, hparams
figures: true            # <run>/figures/*.png: the paper's plots
progress: true           # one tqdm line on stderr (hidden when not a terminal)
log_every_n_epochs: 1
