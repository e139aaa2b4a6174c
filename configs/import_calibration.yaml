# slam-ann-import-calibration: a real wall-calibration recording -> a calibration table.
#   slam-ann-import-calibration bag=<bag> spans=<spans.csv> out=<dir> [beams=[358,359,0,1,2]]
# The robot faces a flat wall at known distances; spans.csv gives, per distance, the time span it
# stood there: `start,end,true_distance` (bag header time, s) or `start_rel,end_rel,true_distance`
# (s after the first scan). Writes <out>/<name>.csv + <name>.json, what slam-ann-train reads.
# Schema: slam_ann/cli/import_calibration.py (ImportCalibrationAppConfig).
defaults:
  - import_calibration_schema
  - override hydra/job_logging: stdout
  - _self_

bag: ???                 # ROS 1 .bag, ROS 2 bag folder, .db3 or .mcap (only scans are read)
spans: ???               # the spans CSV
out: ???                 # folder for the table and its sidecar
name: calibration        # calibration | heldout (training finds heldout.csv next to the table)
format: csv              # csv | parquet
scan_topic: /scan
beams: [0]               # beam indices per scan; LDS-01 beam 0 looks straight ahead
max_beam_angle_deg: 60.0 # beams further off the wall normal are refused
profile: lds01           # sensor profile name written into the table
unit: 0                  # sensor unit id written into the table
overwrite: false         # an existing table is refused unless true

# The table is the artefact: no run folder, no .hydra, no job log.
hydra:
  output_subdir: null
  run:
    dir: .
