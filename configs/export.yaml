# slam-ann-export: a trained corrector -> a checked ONNX file for the robot.
#   slam-ann-export checkpoint=<run>/model.ckpt out=model.onnx
#   slam-ann-export checkpoint=<sweep dir>/best.ckpt out=model.onnx    (or checkpoint=<sweep dir>)
# Writes out (+ <out stem>.json) only after onnx.checker, the runtime contract check and parity
# with the torch model (max |difference| <= tolerance over parity_readings readings spanning and
# exceeding the valid band). Schema: export/config.py (ExportConfig).
defaults:
  - export_schema
  - override hydra/job_logging: stdout
  - _self_

checkpoint: ???          # a Lightning checkpoint (.ckpt) or its run/sweep folder, not the .onnx
                         # file the other apps call corrector=
out: model.onnx          # the .onnx file (its folder is created)
opset: 17                # >= 17
fold: output             # output (5 nodes, torch-exact input scaling) | all (3 nodes) | none
tolerance: 1.0e-5        # m, parity bound
parity_readings: 100000  # readings compared, from 0 to (1 + parity_margin) * range_max
parity_margin: 0.25
seed: 0                  # draws the other features' parity values (beam angle, intensity)
sidecar: true            # <out stem>.json: metadata, parity figures, sha256
device: cpu              # auto | cpu | cuda[:i]: where the parity check runs (torch + onnxruntime)

# One output file, no run folder: nothing else is written (no .hydra, no job log).
hydra:
  output_subdir: null
  run:
    dir: .
