# slam-ann-correct-bag: copy a ROS 1 / ROS 2 bag with every scan corrected by an exported model.
#   slam-ann-correct-bag input=<bag> output=<bag> corrector=<model.onnx> [keep_raw=true] [device=auto]
# ROS 1 in (.bag) -> ROS 1 out (.bag); ROS 2 in (folder, .db3, .mcap) -> ROS 2 bag folder out.
# Only the scan ranges change; every other message is copied byte for byte.
# Schema: slam_ann/cli/correct_bag.py (CorrectBagAppConfig). model= and providers=, the old names of
# corrector= and device=, still work with a one-line deprecation warning.
defaults:
  - correct_bag_schema
  - override hydra/job_logging: stdout
  - _self_

input: ???
output: ???
corrector: ???           # the exported .onnx corrector (as in slam-ann-slam / -evaluate)
scan_topic: /scan
keep_raw: false          # also keep the original scans on raw_topic
raw_topic: /scan_raw
overwrite: false         # an existing output is refused unless true
nonfinite: keep          # keep: NaN/inf readings stay (ROS REP 117) | invalid: written as 0.0
threads: 1               # onnxruntime intra-op threads
device: cpu              # cpu | cuda[:i] (onnxruntime-gpu) | auto: the onnxruntime providers
progress: true           # progress bar on stderr (hidden when stderr is not a terminal)

# The output bag is the artefact: no run folder, no .hydra, no job log.
hydra:
  output_subdir: null
  run:
    dir: .
