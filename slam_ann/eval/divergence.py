"""When a SLAM trial counts as diverged: one rule for every input, build and report.

Most trials of an input land near a good map and a few fail outright (a wrong loop closure, a
corridor slid by metres), so a suite counts failures before it averages errors. A trial
*diverged* when either holds:

* its ATE RMSE exceeds ``max(ate_floor_m, ate_factor x`` the input's median ATE ``)``: far worse
  than the input's typical trial, and worse than any map a user would keep;
* the truth revisits places (``slam_ann.eval.loop_closure``) and more than ``loop_share`` of
  the revisit events have a relative-pose error above ``loop_error_m``: the map holds the same
  walls twice, that far apart, whatever the ATE (a filter that fails on every seed has a high
  median, which the first test alone would forgive). A share rather than the worst event: on a
  log with a hundred revisits (Intel) a trial with a good map can misplace one room briefly.

The median is taken over all trials of the input in the comparison (both builds when paired), so
both sides are judged by the same threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ConfigError


@dataclass(frozen=True)
class DivergenceRule:
    """The thresholds of the rule in the module docstring (metres; ``ate_factor`` is a ratio)."""

    ate_floor_m: float = 0.5
    ate_factor: float = 3.0
    loop_error_m: float = 0.5
    loop_share: float = 0.25

    def __post_init__(self) -> None:
        for name in ("ate_floor_m", "ate_factor", "loop_error_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"divergence.{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.loop_share < 1:
            raise ConfigError(f"divergence.loop_share must be in [0, 1), got {self.loop_share}")

    def ate_threshold(self, ates) -> float:
        """The ATE (m) above which a trial of an input with trials ``ates (n,)`` diverged."""
        a = np.asarray(ates, dtype=np.float64)
        a = a[np.isfinite(a)]
        median = float(np.median(a)) if a.size else 0.0
        return max(self.ate_floor_m, self.ate_factor * median)

    def missed_share(self, loop_errors) -> float:
        """Share of revisit events whose relative-pose error ``loop_errors (E,)`` (m) exceeds
        ``loop_error_m``; 0 when the truth has no revisit."""
        e = np.asarray(loop_errors if loop_errors is not None else [], dtype=np.float64)
        return float(np.mean(~(e <= self.loop_error_m))) if e.size else 0.0

    def diverged(self, ate: float, loop_errors, threshold: float) -> bool:
        """Did a trial with ATE ``ate`` (m) and revisit errors ``loop_errors (E,)`` (m; empty or
        None when the truth has no revisit) diverge, given its input's ``threshold``? A trial
        without an ATE (no pose matched the truth) counts as diverged."""
        if not math.isfinite(ate) or ate > threshold:
            return True
        return self.missed_share(loop_errors) > self.loop_share

    def to_json(self) -> dict:
        """Plain-type dict."""
        return {
            "ate_floor_m": self.ate_floor_m,
            "ate_factor": self.ate_factor,
            "loop_error_m": self.loop_error_m,
            "loop_share": self.loop_share,
        }
