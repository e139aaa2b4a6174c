# How logs are read (slam_ann.io.config.InputConfig). Defaults: the topics `slam-ann-simulate`
# records, which are also what a real Turtlebot3 publishes (/scan in base_scan, /odom from odom to
# base_footprint, its mount on /tf_static).
format: auto            # auto | ros2 | ros1 | carmen (auto: by path)
topics:
  scan: /scan
  odom: /odom           # or /tf: take the odom -> base_footprint transform
  ground_truth: /ground_truth   # skipped when the bag has no such topic; null to ignore it
  tf: true              # read the laser mount from /tf_static
  base_frame: base_footprint
  odom_frame: odom
  world_frame: map
nonfinite: error        # error | invalid (NaN/inf/negative ranges -> 0.0, as the LDS-01 driver)
# s, odometry lag: scan t gets the odometry at stamps[t] + time_offset; auto estimates it from the
# log (slam_ann.sync.lag) and applies it only when |estimate| > lag.z standard errors (else 0.0;
# measured by benchmarks/lag.py: simulated bags, which have no lag, raw -0.020..+0.007 s, applied
# 0.0; the MIT CSAIL log -0.127 s +- 0.013 s, applied); a number turns estimation off
time_offset: auto
laser_profile: null     # null: the profile the bag recorded, else "unknown"
carmen:
  max_range: 80.0       # m; GMapping's maxrange for the classic logs (81.91 m = no return)
  odometry: flaser      # flaser (pose fields of each laser line, as GMapping) | odom (ODOM lines)
  laser_profile: sick_lms
  out_of_order: error   # error | drop laser lines whose timestamp goes back
lag:                    # time_offset=auto (docs/inputs.md says why each value)
  search_s: 0.3         # s, candidates over [-search_s, +search_s]
  step_s: 0.01          # s, candidate spacing (a parabola refines below it)
  bin_deg: 0.5          # angle-histogram bin
  smooth_deg: 1.0       # histogram smoothing (Gaussian std)
  segment_deg: 6.0      # beam span of one direction segment (2 deg: simulated bags off by 0.03 s)
  max_segment_m: 0.5    # longer segments join two surfaces
  max_rotation_deg: 30.0  # largest rotation between two scans searched
  max_gap_s: 1.0        # s, scan pairs further apart are skipped
  huber_deg: 0.5        # Huber loss knee: about one scan pair's rotation noise
  min_peak: 0.3         # skip scan pairs whose histograms correlate less
  min_informative_pairs: 20  # fewer pairs showing a rotation-rate change: use 0.0, warn
  window_s: 60.0        # s, per-window estimates (their spread is reported)
  z: 3.0                # apply the estimate when |estimate| > z * standard error, else 0.0
  systematic_s: 0.0125  # s, estimator bias floor added to the bootstrap error (no-lag bags' RMS)
  block_s: 5.0          # s, bootstrap blocks of informative pairs (about one turn)
  bootstrap_samples: 200
  bootstrap_seed: 0     # fixed: the same log gives the same record
  min_blocks: 4         # fewer blocks with informative pairs: 0.0
