"""Typed evaluation configuration: MapScore, map alignment, occupancy P/R/F1, trajectory
metrics, loop closure and report rendering.

YAML holds the values (``configs/eval/default.yaml``, each with its source); these frozen
dataclasses hold their meaning and validate them in ``__post_init__`` (a bad value raises
``ConfigError``, it is never repaired).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from slam_ann.errors import ConfigError
from slam_ann.grid.spec import FREE_THRESH, OCCUPIED_THRESH
from slam_ann.typed_config import config_from_dict, require_positive

MAPSCORE_MODES = ("trinary", "probability")
TRAJECTORY_ALIGNMENTS = ("se2", "first", "none")
RPE_UNITS = ("frames", "m", "s")
PROPAGATE_FROM = ("previous", "nearest")


@dataclass(frozen=True)
class MapScoreConfig:
    """MapScore (Jamaludin et al., eq. 9) conventions.

    ``mode``: ``"trinary"`` scores the map_server reading of the estimate (free 0 below
    ``free_thresh``, occupied 1 above ``occupied_thresh``, unknown ``unknown_value``), as maps saved
    by map_saver were scored in the paper; ``"probability"`` scores the occupancy probability itself
    (unknown ``unknown_value``). The same thresholds read the ground truth (0/1 maps are unchanged).
    """

    mode: str = "trinary"
    unknown_value: float = 0.5
    occupied_thresh: float = OCCUPIED_THRESH
    free_thresh: float = FREE_THRESH

    def __post_init__(self) -> None:
        if self.mode not in MAPSCORE_MODES:
            raise ConfigError(
                f"eval.map_score.mode must be one of {MAPSCORE_MODES}, got {self.mode!r}"
            )
        if not 0.0 <= self.unknown_value <= 1.0:
            raise ConfigError(
                f"eval.map_score.unknown_value must be in [0, 1], got {self.unknown_value}"
            )
        if not 0.0 <= self.free_thresh <= self.occupied_thresh <= 1.0:
            raise ConfigError(
                "eval.map_score needs 0 <= free_thresh <= occupied_thresh <= 1, got "
                f"{self.free_thresh} / {self.occupied_thresh}"
            )


@dataclass(frozen=True)
class AlignConfig:
    """Automatic map alignment: a coarse-to-fine search over yaw and translation.

    Coarse: every ``coarse_step_deg`` over ``[-yaw_range_deg, yaw_range_deg)``, translation by FFT
    cross-correlation of occupied cells on a grid ``coarse_factor`` times coarser; the best
    ``candidates`` coarse yaws go on. Fine: yaw steps of ``fine_step_deg`` within one coarse
    step, translation searched within ``fine_window_cells`` of the coarse answer at full
    resolution; then a pattern search down to ``refine_min_step_cells`` cells /
    ``refine_min_step_deg``. The truth's occupied cells are blurred with a Gaussian of
    ``blur_sigma_cells`` so the objective has a peak.
    """

    coarse_step_deg: float = 2.0
    fine_step_deg: float = 0.25
    yaw_range_deg: float = 180.0
    coarse_factor: int = 4
    candidates: int = 3
    fine_window_cells: int = 6
    blur_sigma_cells: float = 1.0
    refine_min_step_cells: float = 0.125
    refine_min_step_deg: float = 0.05
    min_occupied_cells: int = 10

    def __post_init__(self) -> None:
        require_positive(
            "eval.align", self, "coarse_step_deg", "fine_step_deg", "yaw_range_deg",
            "blur_sigma_cells",
        )  # fmt: skip
        if self.fine_step_deg > self.coarse_step_deg:
            raise ConfigError(
                f"eval.align.fine_step_deg ({self.fine_step_deg}) must be <= coarse_step_deg "
                f"({self.coarse_step_deg})"
            )
        if self.yaw_range_deg > 180.0:
            raise ConfigError(f"eval.align.yaw_range_deg must be <= 180, got {self.yaw_range_deg}")
        for name in ("coarse_factor", "candidates", "min_occupied_cells"):
            if getattr(self, name) < 1:
                raise ConfigError(f"eval.align.{name} must be >= 1, got {getattr(self, name)}")
        if self.fine_window_cells < 0:
            raise ConfigError(
                f"eval.align.fine_window_cells must be >= 0, got {self.fine_window_cells}"
            )
        if not (self.refine_min_step_cells > 0 and self.refine_min_step_deg > 0):
            raise ConfigError(
                "eval.align.refine_min_step_cells / refine_min_step_deg must be > 0, got "
                f"{self.refine_min_step_cells} / {self.refine_min_step_deg}"
            )


@dataclass(frozen=True)
class OccupancyConfig:
    """Occupied-cell precision/recall/F1: a cell counts as matched within ``tolerance_cells``
    (Chebyshev distance, i.e. a ``(2t+1) x (2t+1)`` square) of an occupied cell of the other map."""

    tolerance_cells: int = 1

    def __post_init__(self) -> None:
        if self.tolerance_cells < 0:
            raise ConfigError(
                f"eval.occupancy.tolerance_cells must be >= 0, got {self.tolerance_cells}"
            )


@dataclass(frozen=True)
class TrajectoryConfig:
    """ATE / RPE / relations: poses matched by timestamp within ``max_dt`` s; ATE after ``align``
    (``se2``: least-squares rotation + translation, no scale; ``first``: first matched poses
    coincide; ``none``); the reference optionally propagated with odometry between its poses
    (``interpolate_reference``, from the ``propagate_from`` reference pose); RPE over ``rpe_delta``
    in ``rpe_unit`` (frames, metres of reference travel or seconds)."""

    max_dt: float = 0.05
    align: str = "se2"
    interpolate_reference: bool = False
    propagate_from: str = "previous"
    rpe_delta: float = 1.0
    rpe_unit: str = "m"

    def __post_init__(self) -> None:
        if not self.max_dt >= 0:
            raise ConfigError(f"eval.trajectory.max_dt must be >= 0, got {self.max_dt}")
        if self.align not in TRAJECTORY_ALIGNMENTS:
            raise ConfigError(
                f"eval.trajectory.align must be one of {TRAJECTORY_ALIGNMENTS}, got {self.align!r}"
            )
        if self.propagate_from not in PROPAGATE_FROM:
            raise ConfigError(
                f"eval.trajectory.propagate_from must be one of {PROPAGATE_FROM}, got "
                f"{self.propagate_from!r}"
            )
        if self.rpe_unit not in RPE_UNITS:
            raise ConfigError(
                f"eval.trajectory.rpe_unit must be one of {RPE_UNITS}, got {self.rpe_unit!r}"
            )
        if not self.rpe_delta > 0:
            raise ConfigError(f"eval.trajectory.rpe_delta must be > 0, got {self.rpe_delta}")


@dataclass(frozen=True)
class LoopClosureConfig:
    """Objective loop-closure criterion: a revisit is a ground-truth pose within
    ``revisit_radius`` m of one at least ``min_travel`` m of travel earlier; the loop is closed when
    every revisit pair's estimated relative pose is within ``max_trans_err`` m and
    ``max_rot_err_deg`` of the truth. Estimate and truth are matched by timestamp within
    ``max_dt``."""

    revisit_radius: float = 1.0
    min_travel: float = 20.0
    max_trans_err: float = 0.2
    max_rot_err_deg: float = 5.0
    max_dt: float = 0.05

    def __post_init__(self) -> None:
        require_positive(
            "eval.loop_closure", self, "revisit_radius", "min_travel", "max_trans_err",
            "max_rot_err_deg",
        )  # fmt: skip
        if not self.max_dt >= 0:
            raise ConfigError(f"eval.loop_closure.max_dt must be >= 0, got {self.max_dt}")


@dataclass(frozen=True)
class ReportConfig:
    """Report rendering: ``figures`` on/off, their ``dpi``, and the ``decimals`` printed in
    report.md (report.json keeps full precision)."""

    figures: bool = True
    dpi: int = 120
    decimals: int = 4

    def __post_init__(self) -> None:
        if self.dpi < 10:
            raise ConfigError(f"eval.report.dpi must be >= 10, got {self.dpi}")
        if not 1 <= self.decimals <= 12:
            raise ConfigError(f"eval.report.decimals must be in [1, 12], got {self.decimals}")


@dataclass(frozen=True)
class EvalConfig:
    """Everything the evaluation library needs, grouped (the ``eval`` config group)."""

    map_score: MapScoreConfig = field(default_factory=MapScoreConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    loop_closure: LoopClosureConfig = field(default_factory=LoopClosureConfig)
    report: ReportConfig = field(default_factory=ReportConfig)

    def to_dict(self) -> dict:
        """Plain-type nested dict (for report.json)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EvalConfig:
        """Inverse of ``to_dict`` (``slam_ann.typed_config.config_from_dict``): an unknown key or
        group raises ``ConfigError`` naming it; a group left out takes its defaults."""
        return config_from_dict(cls, d, "eval")
