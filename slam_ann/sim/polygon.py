"""Polygon shapes the simulated worlds are built of (vertices ``(P, 2)`` in m, anticlockwise)."""

from __future__ import annotations

import numpy as np


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """``(4, 2)`` the anticlockwise corners of an axis-aligned rectangle."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
