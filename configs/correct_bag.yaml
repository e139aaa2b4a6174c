# slam-ann-correct-bag: copy a ROS 1 / ROS 2 bag with every scan corrected by an exported model.
#   slam-ann-correct-bag input=<bag> output=<bag> model=<model.onnx> [keep_raw=true]
# ROS 1 in (.bag) -> ROS 1 out (.bag); ROS 2 in (folder, .db3, .mcap) -> ROS 2 bag folder out.
# Only the scan ranges change; every other message is copied byte for byte.
# Schema: slam_ann/io/bag_rewrite.py (CorrectBagConfig).
defaults:
  - correct_bag_schema
  - override hydra/job_logging: stdout
  - _self_

input: ???
output: ???
model: ???
scan_topic: /scan
keep_raw: false          # also keep the original scans on raw_topic
raw_topic: /scan_raw
overwrite: false         # an existing output is refused unless true
nonfinite: keep          # keep: NaN/inf readings stay (ROS REP 117) | invalid: written as 0.0
threads: 1               # onnxruntime intra-op threads
providers: cpu           # cpu | cuda (onnxruntime-gpu) | auto
progress: true           # progress bar on stderr (hidden when stderr is not a terminal)

# The output bag is the artefact: no run folder, no .hydra, no job log.
hydra:
  output_subdir: null
  run:
    dir: .
