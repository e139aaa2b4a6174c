# slam-ann-selfcal: calibrate the range corrector from a recorded run, without a wall.
#   slam-ann-selfcal input=<bag|clf> out=<dir> [iterations=6] [corrector=<start.onnx>]
#                    [wall=<calibration.csv|model.onnx>] [wall_data=<table.csv>]
#                    [sensor=lds01 sensor.unit=0 sensor.noise.bias_gain=1]   (simulated logs only)
# Per iteration: SLAM -> best map and path -> (reading, expected range) pairs -> LM corrector ->
# ONNX; the next SLAM run uses it. Schema: training/selfcal_config.py (SelfcalConfig).
defaults:
  - selfcal_schema
  - run_dir: default
  - slam: lds01
  - input_opts: default
  - sensor: null                  # the simulated sensor, for the true bias curve only
  - data@train.data: calibration
  - model@train.model: corrector  # one width (hidden 20), as slam-ann-train's default
  - optim@train.optim: lm
  - trainer@train.trainer: quiet
  - _self_

input: ???
out: outputs/selfcal/${now:%Y-%m-%d_%H-%M-%S}
iterations: 6          # the most SLAM -> pairs -> train rounds
stop:                  # stop earlier once the corrector and the path settle (slam_ann/selfcal/convergence.py)
  rule: converged      # converged | cap (always run every iteration)
  curve_rms: 0.001     # m: the learned correction moved less than this RMS since the last iteration
  score_gain: 0.002    # and the SLAM run's mean match score rose by less than this share
  min_iterations: 2
corrector: null        # model the first SLAM run corrects with; null: raw readings
wall: null             # wall calibration.csv (a model is trained on it) or a wall-trained model.onnx
wall_data: null        # table the MSEs are compared on; null: heldout.csv next to wall, else wall
pairs:                 # slam_ann/selfcal/pairs.py (PairConfig) says why each test exists
  min_free_cells: 2    # free cells the ray crosses before its hit
  min_scans: 3         # scans with an endpoint in the hit cell
  window: 1            # cells: the local wall line is fitted over a (2w+1)^2 window
  min_support: 3       # occupied cells with endpoints in that window (fewer: a wall's end)
  max_flatness: 0.5    # spread across / along the local line (above: a corner)
  max_incidence_deg: 60.0   # angle between beam and wall normal (above: grazing)
  max_residual: 0.2    # m, |reading - expected| above it: another surface
  tail_k: 3.5          # residual tails: outside median +- k * 1.4826 MAD per range bin
  tail_bin: 0.1        # m
  tail_min_rows: 20
  tail_floor: 0.001    # m: the robust std is never taken below it
  leave_one_out: true  # the beam's own endpoint is left out of its wall line
  occ_thresh: null     # null: slam.occ_thresh
submaps:               # where pairs are cast (slam_ann/selfcal/submap.py)
  travel: 0.0          # m of SLAM path per local map in iteration 1; 0: the run's whole final map
  growth: 2.0          # each later iteration's stretches this many times longer (as long as the path: the final map)
  min_scans: 10        # a shorter stretch joins the one before it
train:
  data:
    path: ${out}/calibration.csv   # set per iteration to <out>/iter_<i>/calibration.csv
    heldout_path: ""
  seed: ${seed}
  device: cpu          # the net is tiny and LM solves in float64
  trainer:
    progress: ${progress}
export:
  opset: 17
  fold: output
  tolerance: 1.0e-05   # m: largest |onnxruntime - torch| accepted
  parity_readings: 100000
  parity_margin: 0.25
curve:                 # the comparison with the true bias (sensor=) over true distances
  d_min: 0.2
  d_max: 3.3
  step: 0.01
  pivot: 1.5           # the lds01 model's bias_pivot
  target_rmse: 0.01    # m, the RMSE a calibration should reach (report: within_target)
  tolerance: 0.005     # m RMS: a part (offset, slope, wave) within it counts as recovered
distance_step: 0.001   # m, expected ranges are written rounded to it
band_quantile: 0.001   # corrector band = [q, 1-q] quantiles of the pairs' readings (outside: unchanged)
scale: auto            # auto | map: the map's own scale | odometry: expected ranges divided by SLAM path length / odometry's
odometry_scale_std: 0.005   # auto: the odometry's own length-scale std (a wheel radius known to ~0.5 %)
scale_z: 3.0           # auto: odometry when the lengths disagree by more than this many standard errors
scale_step: 1.0        # share of the measured scale one iteration removes (scale=odometry)
min_pairs: 200
seed: 0
device: auto           # SLAM: auto | cpu | cuda
backend: auto
threads: null
previews: true
progress: true
