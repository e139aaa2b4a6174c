# A calibration table (slam_ann/io/calibration.py): readings of a wall at known distances.
# Schema: training/config.py (DataConfig, CleaningConfig).
path: ???              # calibration.csv (or .parquet) with its .json sidecar
heldout_path: null     # null: heldout.csv next to path if present; "" disables held-out metrics
heldout_within_span: true   # the corrector interpolates: held-out distances outside the grid span are dropped
# MATLAB dividerand: seeded random split of the rows.
train_ratio: 0.7
val_ratio: 0.15
test_ratio: 0.15
cleaning:
  drop_invalid: true   # drop 0.0 (driver dropout) and readings outside [range_min, range_max]
  range_min: null      # null: the sidecar's sensor.range_min (LDS-01: 0.12 m), else open
  range_max: null      # null: the sidecar's sensor.range_max (LDS-01: 3.5 m), else open
  min_valid_fraction: 0.9   # a distance with fewer valid readings is censored by the band: drop it
  outlier_k: 5.0       # per distance |r - median| > k * 1.4826 MAD is an outlier (0 disables)
