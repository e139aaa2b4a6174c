# slam-ann-pipeline: calibrate -> width sweep -> ONNX export -> simulated run -> evaluation.
#   slam-ann-pipeline out=runs/default
#   slam-ann-pipeline out=runs/full widths='[5,10,15,20,25,30,35,40,45,50,55,60]'
#   slam-ann-pipeline out=runs/gazebo experiment=finding_gazebo_world
# Re-running with the same out= resumes: a stage whose configuration and inputs did not change is
# skipped (markers in <out>/stages/). Schema: training/pipeline.py (PipelineConfig).
defaults:
  - pipeline_schema
  - run_dir: default
  - sensor: lds01                 # the unit that is calibrated and driven (same sensor.unit)
  - calibration: default
  - optional calibration_profile@calibration: ${sensor}
  - data@train.data: calibration
  - model@train.model: corrector
  - optim@train.optim: lm
  - trainer@train.trainer: quiet
  - world: corridor_loop
  - drive: turtlebot3_burger
  - slam: lds01
  - eval: default
  - _self_
  - experiment: null              # after _self_: an experiment file overrides the values below

out: outputs/pipeline/${now:%Y-%m-%d_%H-%M-%S}
seed: 0
# Width sweep: a reduced grid so the default finishes in minutes; the paper's full grid is
# widths='[5,10,15,20,25,30,35,40,45,50,55,60]' (or experiment=pipeline_full_grid).
widths: [5, 10, 20, 30]
select: test           # test (as the paper) | heldout | val: the error that picks the best width
n_jobs: 1              # widths trained in parallel (joblib processes, one torch thread each)
train:
  data:
    path: ${out}/calibration/calibration.csv
  seed: ${seed}
  device: cpu
  trainer:
    progress: ${progress}
export:
  opset: 17
  fold: output
  tolerance: 1.0e-05   # m: largest |onnxruntime - torch| accepted
  parity_readings: 100000
  parity_margin: 0.25
# The SLAM run: the world's default route, whole (corridor_loop: ~118 m, ~1000 s, 5000 scans).
route: null
duration_s: null
bag_format: ros2
start_stamp: 1700000000.0   # s (ROS reads stamp 0 as "latest"), as slam-ann-simulate
# Evaluation (slam-ann-evaluate's keys): 10 trials per condition, 30 particles (slam=lds01), as
# the paper ran.
trials: 10
gt_mode: observed      # what a noise-free laser saw along the true path (see slam-ann-evaluate)
alignment: auto
objective: mapscore
device: auto
backend: auto
threads: null
previews: true
tensorboard: true
force: false
progress: true
