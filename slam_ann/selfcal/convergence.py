"""When self-calibration has converged: the corrector and the SLAM path stop changing.

Each iteration maps with the previous corrector and learns a new one. Two things tell whether
another round can still help: how far the learned correction moved (RMS over the readings the
pairs covered: the next map would be built from nearly the same ranges), and whether the map the
corrector produced explains its own scans better (the SLAM run's mean match score: a map broken
by a missed loop or shrunk by a range scale scores its scans lower, and a better corrector raises
it). The rule stops once both have settled, never before ``min_iterations``; the iteration cap
bounds the run whatever happens.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from slam_ann.errors import ConfigError


@dataclass(frozen=True)
class StopRule:
    """``curve_rms`` (m): the learned correction moved less than this RMS since the previous
    iteration; ``score_gain``: the SLAM run's mean match score rose by less than this share of
    the previous run's; ``min_iterations``: never stop before. ``rule``: ``converged`` (stop when
    both hold) or ``cap`` (run every iteration up to the cap)."""

    rule: str = "converged"
    curve_rms: float = 0.001
    score_gain: float = 0.002
    min_iterations: int = 2

    def __post_init__(self) -> None:
        if self.rule not in ("converged", "cap"):
            raise ConfigError(f"stop.rule must be converged or cap, got {self.rule!r}")
        if not self.curve_rms > 0:
            raise ConfigError(f"stop.curve_rms must be > 0 m, got {self.curve_rms}")
        if not self.score_gain >= 0:
            raise ConfigError(f"stop.score_gain must be >= 0, got {self.score_gain}")
        if self.min_iterations < 1:
            raise ConfigError(f"stop.min_iterations must be >= 1, got {self.min_iterations}")


@dataclass(frozen=True)
class Verdict:
    """After one iteration: ``stop`` and why (``reason``), with the figures it was judged on."""

    stop: bool
    reason: str
    curve_change_rms_m: float
    score_gain: float | None

    def to_dict(self) -> dict:
        """Plain types."""
        return asdict(self)


def curve_change(previous: np.ndarray, current: np.ndarray) -> float:
    """RMS (m) of the difference of two corrections ``(G,)`` over the same readings."""
    a, b = np.asarray(previous, dtype=np.float64), np.asarray(current, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"need two corrections (G,) alike, got {a.shape}, {b.shape}")
    return float(np.sqrt(np.mean((b - a) ** 2)))


def judge(
    rule: StopRule,
    iteration: int,
    cap: int,
    change_rms: float,
    score: float,
    previous_score: float | None,
) -> Verdict:
    """Whether to stop after ``iteration`` (1-based) of at most ``cap``: its correction moved
    ``change_rms`` (m) from the previous one, and its SLAM run's mean match score was ``score``
    (the previous iteration's run: ``previous_score``, None for the first)."""
    gain = None
    if previous_score is not None and previous_score > 0:
        gain = (score - previous_score) / previous_score
    if iteration >= cap:
        return Verdict(True, "cap", change_rms, gain)
    if rule.rule == "cap" or iteration < rule.min_iterations:
        return Verdict(False, "continue", change_rms, gain)
    settled = change_rms < rule.curve_rms
    # A first iteration has no earlier run to compare its map with: it cannot have settled.
    flat = gain is not None and gain < rule.score_gain
    if settled and flat:
        return Verdict(True, "converged", change_rms, gain)
    return Verdict(False, "continue", change_rms, gain)
