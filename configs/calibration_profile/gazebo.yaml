# The paper's protocol in Gazebo: from 0.05 m (inside the laser's 0.12 m minimum: those
# readings are all 0.0, as in the paper's table), 2500 readings per distance.
extra_distances: [0.05]
readings_per_distance: 2500
