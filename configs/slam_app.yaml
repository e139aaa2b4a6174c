# slam-ann-slam: the batched RBPF on a bag or CARMEN log.
#   slam-ann-slam input=<bag dir|.bag|.clf[.gz]> out=<dir> [slam=gmapping|gmapping_carmen|turtlebot3]
#                 [slam.particles=30] [trials=K] [corrector=<model.onnx>] [seed=0] [device=auto]
defaults:
  - slam_app_schema
  - run_dir: default
  - slam: gmapping
  - input_opts: default
  - _self_
input: ???
out: outputs/slam/${now:%Y-%m-%d_%H-%M-%S}
corrector: null
trials: 1
trial_batch: null   # trials per RBPF batch; null: auto (4 on CPU, all on CUDA); same results, memory grows with it
batch_pool_mib: 512 # auto on CPU: fewer trials per batch where their map tiles would pass this (MiB); null: no limit
seed: 0
device: auto        # auto | cpu | cuda
backend: auto       # auto (native C kernels on CPU, tensor programs on CUDA) | native | torch | compile
threads: null       # torch/OpenMP threads; null: torch's default
progress: true
tensorboard: true

hydra:
  sweep:
    # One folder per job, numbered (two inputs with the same name cannot collide) and named by the
    # input and the job's other overrides, as slam-ann-evaluate's: e.g. 0_corridor, 1_intel.
    subdir: ${hydra:job.num}_${slam_ann.job_name:${input},${hydra:job.override_dirname}}
  job:
    config:
      override_dirname:
        # run_dir/default's list plus the keys that schedule or show, not what a job computes.
        exclude_keys: [out, input, corrector, device, progress, tensorboard, threads]
