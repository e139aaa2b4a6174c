# Evaluation conventions (slam_ann.eval.config.EvalConfig). Each value with its source.
map_score:
  # Paper (Jamaludin et al.), eq. 9 and Tables 1-2: maps saved by map_saver were scored, so the
  # default reads the estimate as map_server does (free 0 / occupied 1 / unknown).
  mode: trinary            # trinary | probability
  unknown_value: 0.5       # unknown cells count as p = 0.5 (map_server's "unknown" midpoint)
  occupied_thresh: 0.65    # map_server / map_saver default occupied_thresh
  free_thresh: 0.196       # map_server / map_saver default free_thresh
align:
  # Automatic alignment (issue "MapScore and map metrics"): coarse-to-fine over yaw and translation.
  coarse_step_deg: 2.0     # coarse yaw step over the full circle
  fine_step_deg: 0.25      # fine yaw step within one coarse step of each candidate
  yaw_range_deg: 180.0     # search [-180, 180): the SLAM frame's heading is arbitrary
  coarse_factor: 4         # the coarse FFT search runs on a grid 4x coarser
  candidates: 3            # best coarse yaws refined (symmetric rooms have several peaks)
  fine_window_cells: 6     # full-resolution translation window around the coarse answer (> factor/2)
  blur_sigma_cells: 1.0    # Gaussian blur of the truth's occupied cells: a peaked objective
  refine_min_step_cells: 0.125   # pattern search stops below 1/8 cell ...
  refine_min_step_deg: 0.05      # ... and 0.05 deg
  min_occupied_cells: 10   # fewer occupied cells in either map: nothing to align on (error)
occupancy:
  tolerance_cells: 1       # issue: occupied-cell precision/recall/F1 "with a tolerance of one cell"
trajectory:
  max_dt: 0.05             # the MIT CSAIL evaluation's rule: poses matched within 0.05 s
  align: se2               # the same evaluation: ATE after SE(2) alignment (no scale)
  interpolate_reference: false   # true for the CSAIL reference (needs the raw odometry)
  propagate_from: previous # propagate from the last reference pose at or before t (issue)
  rpe_delta: 1.0
  rpe_unit: m              # RPE over 1 m of reference travel
loop_closure:
  # Issue "Loop closure": revisit = pose within 1 m of one at least 20 m of travel earlier;
  # closed when every revisit pair is within 0.2 m and 5 degrees of the truth.
  revisit_radius: 1.0
  min_travel: 20.0
  max_trans_err: 0.2
  max_rot_err_deg: 5.0
  max_dt: 0.05             # same timestamp matching as the trajectory metrics
report:
  figures: true
  dpi: 120
  decimals: 4              # report.md prints 4 decimals; report.json keeps full precision
