"""slam-ann: neural range correction for low-cost lidars, and a batched torch RBPF to measure it.

Layers, one direction: ``slam_ann`` (this library) never imports ``training/`` or ``export/``
(installed as ``slam_ann_training`` and ``slam_ann_export``); it imports neither Lightning nor
onnxruntime at import time, and ``slam_ann.runtime`` imports no torch.

Importing the package changes one piece of process-wide state: it sets ``OMP_WAIT_POLICY`` to
``PASSIVE`` in ``os.environ`` unless the variable is already set
(``tests/unit/test_omp_wait_policy.py``).
"""

import os

# libgomp reads OMP_WAIT_POLICY once, when it loads, and torch loads it (the C kernels then bind
# to torch's copy): set here, before anything imports torch. Idle OpenMP threads then sleep
# instead of spinning between parallel regions, which costs less CPU for the same map
# (docs/benchmarks.md, "OpenMP wait policy"). A value the user sets wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
