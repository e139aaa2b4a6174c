#!/usr/bin/env bash
# The device check in one call: the GPU tests, then benchmarks/gpu_check.py (MIT CSAIL's first
# 1000 readings through the tensor RBPF at K = 1, 10 and 100 on CUDA; JSON on stdout, one JSON
# line per step on stderr; docs/benchmarks.md "GPU check" describes every field).
#   bash benchmarks/gpu_check.sh [--dry-run] [--csail <mit-csail.clf.gz>] [gpu_check.py options]
# --dry-run: the same steps on the CPU device with K = 1 and 2 on 120 readings (the test suite's
# slow marker runs it). Run from anywhere; it works in the repository root.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pytest -q -m gpu -p no:cacheprovider tests/unit/rbpf/test_rbpf_gpu.py \
    tests/unit/runtime/test_runtime_corrector.py tests/unit/export/test_export_onnx.py
python benchmarks/gpu_check.py "$@"
