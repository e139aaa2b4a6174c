"""Time synchronisation of laser and odometry: the lag estimator and the readers' offset."""
