# Default route of turtlebot3_house (ours): from the ROS 1 spawn (-3.0, 1.0) in the living room,
# once round the dining table, through the hallway (y ~0.375 between the front wall and the
# small room) into the east room, once round its table, and back the same way home. ~39 m,
# ~6 min at 0.12 m/s; both table loops close, and the return revisits the hallway.
# Every stretch keeps >= 0.42 m from the walls (robot radius 0.105 m).
start_pose: [-3.0, 1.0, 0.0]
waypoints:
  - [-1.0, 1.4]
  - [-1.0, 3.6]
  - [-4.2, 3.6]
  - [-4.2, 1.4]
  - [-1.0, 1.4]
  - [-0.6, 0.375]
  - [3.0, 0.375]
  - [3.2, 1.3]
  - [6.7, 1.3]
  - [6.7, 4.3]
  - [3.2, 4.3]
  - [3.2, 1.3]
  - [3.0, 0.375]
  - [-0.6, 0.375]
  - [-2.4, 1.0]
  - [-3.0, 1.0]
