# A real low-cost HLS-LFCD LDS-01 unit (Turtlebot3 Burger).
# Geometry and timing: LDS-01 datasheet (ROBOTIS e-Manual, "LDS-01 specifications"): 360 samples at
# 1 deg, 300 rpm = 5 Hz, distance range 120-3500 mm; the driver (hls_lfcd_lds_driver) publishes 0.0
# for an invalid reading and time_increment = scan_time / 360 (the head spins).
name: lds01
beams: 360
angle_min_deg: 0.0
angle_increment_deg: 1.0
range_min: 0.12
range_max: 3.5
rate_hz: 5.0
spin: true
mount: [-0.032, 0.0, 0.0]   # base_scan in base_footprint, turtlebot3_burger.urdf (x, y, yaw)
frame_id: base_scan
unit: 0                      # seeds this unit's own bias curve: each simulated robot has its own
noise:
  # Random noise: the paper's unit reached MSE 9.55e-5 m^2 after correction (Jamaludin et al. 2023),
  # i.e. ~1 cm std once the bias is removed -- far below the datasheet precision (+-10 mm, +-3.5 %).
  # 0.007 + 0.0015 d gives 1.0 cm at 2 m (mean variance 9.6e-5 m^2 over 0.1-3.5 m), growing mildly.
  std0: 0.007
  std_slope: 0.0015
  # Dropouts and outliers: our assumption for a cheap triangulation unit (the paper reports none);
  # small enough to leave the MSE figures to noise and bias once outliers are screened.
  dropout_prob: 0.01
  outlier_prob: 0.001
  # Systematic error: a smooth nonlinear curve of a few cm, drawn per unit inside the datasheet
  # accuracy (+-15 mm below 0.5 m, +-5 % from 0.5 to 3.5 m): offset + slope + one slow wave.
  bias_enabled: true         # false = bias_gain 0 (kept for older configs)
  # Bias size: b = clip(bias_gain * curve, +-envelope) at each range; 0 = unbiased,
  # 1 = this unit's own curve (the default), larger values saturate
  # at the envelope below (accuracy_* x envelope_margin), i.e. never outside the datasheet.
  bias_gain: 1.0
  bias_offset_range: [-0.005, 0.015]
  bias_scale_range: [0.005, 0.015]
  bias_pivot: 1.5
  bias_amp_range: [0.006, 0.015]
  bias_period_range: [1.0, 2.0]
  accuracy_near_abs: 0.015
  accuracy_near_limit: 0.5
  accuracy_far_frac: 0.05
  accuracy_blend_width: 0.2
  envelope_margin: 0.9
  angle_bias_amp: 0.0        # optional beam-angle dependence (spinning head); off by default
