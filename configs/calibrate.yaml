# slam-ann-calibrate: the paper's wall-calibration protocol in simulation.
#   slam-ann-calibrate sensor=<gazebo|lds01> seed=<int> out=<dir> [calibration.distances=heldout]
# Writes <out>/calibration.csv + calibration.json (sidecar) and, by default, the held-out table
# <out>/heldout.csv + heldout.json (distances between the grid's, an independent draw).
# The protocol follows the sensor: calibration/default.yaml (the real unit's: 0.1..3.5 m,
# 2000 readings) overridden by calibration_profile/<sensor>.yaml where one exists (gazebo: the
# paper's simulation, from 0.05 m, 2500 readings).
defaults:
  - calibrate_schema
  - run_dir: default
  - sensor: gazebo
  - calibration: default
  - optional calibration_profile@calibration: ${sensor}
  - _self_

seed: 0
