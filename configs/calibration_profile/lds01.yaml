# The real LDS-01 unit: the protocol of calibration/default.yaml (from 0.1 m, 2000 readings).
{}
