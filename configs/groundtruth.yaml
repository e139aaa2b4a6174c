# slam-ann-groundtruth: a ground-truth map to score SLAM maps against.
#   slam-ann-groundtruth method=world world=<name|map.yaml> out=<dir>
#   slam-ann-groundtruth method=observed world=<name|map.yaml> input=<bag> out=<dir>
#   slam-ann-groundtruth method=observed_processed world=<name|map.yaml> input=<bag> out=<dir>
#   slam-ann-groundtruth method=poses input=<bag|log> [poses=<trajectory.tum>] out=<dir>
#   slam-ann-groundtruth method=slam input=<long multi-loop bag|log> [slam.particles=100] out=<dir>
# Schema: slam_ann/cli/groundtruth.py (GroundTruthAppConfig). Writes <out>/gt_map.pgm + .yaml.
defaults:
  - groundtruth_schema
  - run_dir: default
  - slam: lds01
  - input_opts: default
  - world: null        # world=<name> picks configs/world/<name>.yaml; world=<map.yaml> a map world
  - _self_

method: auto           # auto | world | observed | observed_processed | poses | slam
input: null            # a log: bag folder / .bag / .db3 / .mcap / CARMEN .clf[.gz]
poses: null            # TUM trajectory for method=poses; null: the log's ground-truth poses
seed: 0
device: auto
backend: auto
threads: null
progress: true
out: outputs/groundtruth/${now:%Y-%m-%d_%H-%M-%S}
slam:
  # method=slam: the reference map from a long multi-loop run wants many particles (the paper's
  # reference maps were GMapping maps of such runs); 100 as the Turtlebot3 package's default.
  particles: 100
