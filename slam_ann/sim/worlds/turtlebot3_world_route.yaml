# Default route of turtlebot3_world (ours): from the ROS 2 spawn (-2.0, -0.5) once round the
# 3 x 3 cylinders (outer loop), then round the central cylinder through the lanes between them,
# back to the outer loop's first corner (closing it a second time) and home. ~22 m, ~4 min at
# 0.12 m/s. Every stretch keeps >= 0.28 m from the walls (robot radius 0.105 m).
start_pose: [-2.0, -0.5, 0.0]
waypoints:
  - [-1.65, -1.65]
  - [1.65, -1.65]
  - [1.65, 1.65]
  - [-1.65, 1.65]
  - [-1.65, -0.55]
  - [0.55, -0.55]
  - [0.55, 0.55]
  - [-0.55, 0.55]
  - [-0.55, -1.65]
  - [-1.65, -1.65]
  - [-2.0, -0.5]
