# The Turtlebot3 Burger's simulated LDS in Gazebo.
# Source: turtlebot3_description / turtlebot3_gazebo model.sdf of the burger (ROBOTIS, Apache-2.0):
# <samples>360</samples>, <min>0.120</min>, <max>3.5</max>, <resolution>0.015</resolution>,
# <noise type="gaussian"><mean>0.0</mean><stddev>0.01</stddev></noise>, <update_rate>5</update_rate>.
# Gazebo's range <resolution> is not applied as quantisation by the ray plugin, so none here.
name: gazebo
beams: 360
angle_min_deg: 0.0
angle_increment_deg: 1.0
range_min: 0.12
range_max: 3.5
rate_hz: 5.0
spin: false          # Gazebo's ray sensor fires all samples at the same instant
mount: [-0.032, 0.0, 0.0]   # base_scan in base_footprint, turtlebot3_burger.urdf (x, y, yaw)
frame_id: base_scan
unit: 0
noise:
  std0: 0.01         # model.sdf stddev, constant over distance (the paper saw +-0.04 m spread)
  std_slope: 0.0
  dropout_prob: 0.0
  outlier_prob: 0.0
  bias_enabled: false
