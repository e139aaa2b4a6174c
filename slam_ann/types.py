"""The dimension glossary every shape in slam-ann is written in.

=====  ==========================================================
 K     independent trials (seeds) run in one batch
 N     particles per trial
 B     beams per scan
 H, W  grid rows (y, bottom row 0 in memory) and columns (x)
 S     candidate poses scored at once (scan matching)
 T     frames (scans) of a log
 L     samples along a ray
 M     readings in a calibration table
=====  ==========================================================

Units are SI and radians; anything else carries a suffix (``fov_deg``, ``stamp_ns``). Poses are
``(..., 3)`` tensors or arrays ``(x, y, yaw)`` in metres and radians. Batch dimensions go in front:
``poses (K, N, 3)``, ``log_weights (K, N)``, ``maps (K, N, H, W)``.
"""

from __future__ import annotations

DIMENSIONS: dict[str, str] = {
    "K": "independent trials (seeds) run in one batch",
    "N": "particles per trial",
    "B": "beams per scan",
    "H": "grid rows (y)",
    "W": "grid columns (x)",
    "S": "candidate poses scored at once",
    "T": "frames (scans) of a log",
    "L": "samples along a ray",
    "M": "readings in a calibration table",
}
