# Turtlebot3 Burger (ROBOTIS e-Manual, "TurtleBot3 specifications"; turtlebot3_description
# burger URDF; turtlebot3 nav2 params): a differential drive.
name: turtlebot3_burger
wheel_radius: 0.033        # m (e-Manual / turtlebot3_node burger.yaml)
wheel_separation: 0.160    # m (burger.yaml)
robot_radius: 0.105        # m, nav2 burger robot_radius (footprint 138 x 178 mm)
max_linear_speed: 0.22     # m/s (e-Manual: maximum translational velocity)
max_angular_speed: 2.84    # rad/s (e-Manual: 162.72 deg/s)
linear_accel: 0.5          # m/s^2, our assumption (gentle teleop)
angular_accel: 3.0         # rad/s^2, our assumption
# Route following, like the paper's slow teleop runs (our controller):
cruise_speed: 0.12         # m/s on straights
turn_speed: 0.5            # rad/s turning in place
turn_in_place_threshold: 0.35   # rad: a larger heading error stops the robot to turn in place
heading_tolerance: 0.02    # rad: turning in place ends within this heading error
waypoint_tolerance: 0.03   # m: a waypoint counts as reached within this distance
heading_gain: 2.0          # 1/s, steering gain toward the lookahead point
lookahead: 0.3             # m ahead on the segment (pure pursuit)
approach_gain: 1.0         # 1/s: speed = gain x distance before a waypoint where it must turn
clearance: 0.0             # m of margin beyond robot_radius demanded of every route stretch
encoder_ticks_per_rev: 4096    # Dynamixel XL430-W250 encoder resolution
physics_rate_hz: 100.0     # integration rate of the simulation
odom_rate_hz: 30.0         # /odom rate in the bag (turtlebot3_node publishes at ~30 Hz)
stall_margin: 60.0         # s beyond the planned time before a waypoint counts as unreachable
odometry:
  # Our assumptions, tuned so that closing corridor_loop's 110 m loop is not trivial (odometry
  # 2.4-6.8 m and 7-17 deg off on return, seeds 0-7) while turtlebot3_world's 22 m route ends
  # within 0.3 m and 6 deg, turtlebot3_house's 38 m one within 1.1 m and 11 deg.
  slip_std: 0.001                   # per-wheel random slip: 1 mm std over 1 m of travel
  radius_error: [0.0001, -0.0001]   # left/right wheel scale error: 1.25 mrad/m heading drift
  separation_error: 0.005           # odometry's track width 0.5 % off: rotations 0.5 % off
