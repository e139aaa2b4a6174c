# For sweeps and CI: no TensorBoard, no figures, no progress line (metrics.json and model.ckpt only).
threads: null
tensorboard: false
figures: false
progress: false
log_every_n_epochs: 1
