"""slam-ann: neural range correction for low-cost lidars, and a batched torch RBPF to measure it.

Layers, one direction: ``slam_ann`` (this library) never imports ``training/`` or ``export/``
(installed as ``slam_ann_training`` and ``slam_ann_export``); it imports neither Lightning nor
onnxruntime at import time, and ``slam_ann.runtime`` imports no torch.
"""

__version__ = "0.1.0"
