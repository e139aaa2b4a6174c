# slam-ann-evaluate: K SLAM trials without and K with a range corrector, scored against a truth.
#   slam-ann-evaluate input=<bag|log> gt=<gt_map.yaml|world name> corrector=<model.onnx> \
#       trials=10 out=<dir> [slam=lds01] [seed=0]
#   slam-ann-evaluate -m input=a/bag,b/bag gt=corridor_loop corrector=m.onnx out=<dir> \
#       hydra/launcher=joblib                       (one job per input; then a summary table)
#   slam-ann-evaluate -m experiment=tune_gmapping input=<bag> gt=<gt> out=<dir>    (Optuna)
# Schema: slam_ann/cli/evaluate.py (EvaluateAppConfig); every key below is documented there.
defaults:
  - evaluate_schema
  - run_dir: default
  - slam: lds01
  - input_opts: default
  - eval: default
  - _self_
  - experiment: null   # after _self_: an experiment file overrides the values below

input: ???
gt: ???                # map_server YAML, or a world: turtlebot3_world | turtlebot3_house | corridor_loop
# auto | observed | observed_processed | raster | map. auto: world + true poses ->
# observed_processed (the noise-free laser of the scans the filter processes, beams as its map
# update uses them: what the map can hold). Measured on the pipeline's corridor_loop run (lds01,
# 3 trials): 18 % of observed's cells no map can hold; coverage 0.78 vs 0.93 (docs/evaluation.md).
gt_mode: auto
gt_resolution: ${slam.delta}   # m, the grid of a world's truth: the SLAM map's cell size
gt_margin: 0.5         # m around a world's obstacles (as the shipped Turtlebot3 maps)
corrector: null        # model.onnx (or a training .ckpt); null: only without_corrector
correctors: []         # more named correctors, e.g. [wall:a.onnx,self:b.onnx]: conditions with_wall, with_self
trials: 10             # K per condition (the paper ran 10)
trial_batch: null      # trials per RBPF batch; null: auto (4 on CPU, all K on CUDA); same results
batch_pool_mib: 512    # auto on CPU: fewer trials per batch where their map tiles would pass this (MiB); null: no limit
seed: 0                # trial k uses seed + k, in both conditions (paired)
out: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
alignment: auto        # auto | poses | identity | automatic
objective: mapscore    # mapscore | free | occupied | f1 | ate: what the task returns
objective_condition: null   # any condition; null: with_corrector (or the first named) when given, else without
device: auto           # auto | cpu | cuda
backend: auto          # auto | native | torch | compile
threads: null          # torch threads; null: torch's default (1 per job under joblib/ray/submitit)
progress: true
previews: true         # map.png per trial
tensorboard: true

hydra:
  sweep:
    # One folder per job, numbered (so two inputs with the same name cannot collide) and named by
    # the input and the job's other overrides, e.g. 0_corridor or 3_run,slam.particles=12.
    subdir: ${hydra:job.num}_${slam_ann.job_name:${input},${hydra:job.override_dirname}}
  job:
    config:
      override_dirname:
        # run_dir/default's list plus the keys that select or schedule, not what a job computes.
        exclude_keys: [out, data.path, input, gt, corrector, checkpoint, device, experiment,
                       progress, previews, tensorboard, threads]
  callbacks:
    evaluate_summary:
      # At the end of a multirun: summary.md/.csv/.json of every job's report.json.
      _target_: slam_ann.cli.evaluate_summary.EvaluateSummaryCallback
