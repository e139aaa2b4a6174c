# Wall calibration protocol (Jamaludin et al. 2023): beam 0 perpendicular to a flat wall,
# distances every 0.1 m up to 3.5 m, N readings per distance. These are the real robot's values
# (from 0.1 m, 2000 readings); calibration_profile/gazebo.yaml holds the simulation's.
distances: grid          # grid | heldout | both (what calibration.csv holds)
start: 0.1               # m, first grid distance (laser to wall)
stop: 3.5                # m, last grid distance
step: 0.1                # m
extra_distances: []      # m, added to the grid
heldout_start: 0.15      # m: held-out distances 0.15, 0.25, ..., 3.45, between the grid points
heldout_stop: 3.45
readings_per_distance: 2000
beam_half_width_deg: 0.0 # > 0 also records the beams within this angle of beam 0 (D / cos a)
write_heldout: true      # also write heldout.csv (skipped when distances is heldout)
format: csv              # csv | parquet (needs pyarrow)
