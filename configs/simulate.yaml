# slam-ann-simulate: drive a simulated Turtlebot3 through a world and record the run.
#   slam-ann-simulate world=<name|map.yaml> [route=<route.yaml>] sensor=<gazebo|lds01> \
#       duration_s=<float> seed=<int> out=<dir> [bag_format=ros1]
# world=<path/to/map.yaml> loads a map_server map (the app rewrites it to
# world.name=map world.map=<path>); a map world needs route=<file>.
defaults:
  - simulate_schema
  - run_dir: default
  - world: turtlebot3_world
  - sensor: gazebo
  - drive: turtlebot3_burger
  - _self_

route: null            # route YAML (start_pose, waypoints); null = the world's default route
duration_s: null       # s; null = until the route ends (the run stops at whichever comes first)
seed: 0
bag_format: ros2       # ros2: <out>/bag/ ; ros1: <out>/run.bag
start_stamp: 1700000000.0   # s, first scan's stamp (epoch scale; ROS reads stamp 0 as "latest")
device: cpu            # torch device for ray casting (cuda works; results equal to ~1e-12 m)
progress: true         # progress bar on stderr (hidden when stderr is not a terminal)
