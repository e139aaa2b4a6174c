"""``slam-ann-selfcal``'s configuration schema and the training config it derives per run."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from slam_ann.errors import ConfigError
from slam_ann.io.config import InputConfig
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.selfcal.convergence import StopRule
from slam_ann.selfcal.pairs import PairConfig
from slam_ann.selfcal.submap import SubmapConfig
from slam_ann.sensor.spec import SensorConfig
from slam_ann.typed_config import require_choice
from slam_ann_export.config import ExportOptions
from slam_ann_training.config import TrainConfig

TABLE_SUFFIXES = (".csv", ".parquet")
MODEL_SUFFIXES = (".onnx", ".ckpt", ".pt")
#: The extra columns of a self-calibration table (numeric; the reader skips them).
EXTRA_COLUMNS = ("used_reading", "incidence", "frame", "beam", "scans_seen")
SCALES = ("auto", "odometry", "map")


@dataclass(frozen=True)
class CurveOptions:
    """Where the learned correction is compared with the true bias (m): true distances
    ``d_min..d_max`` every ``step``; ``pivot`` of the offset + slope split (the sensor model's
    ``bias_pivot``); ``target_rmse`` the RMSE a calibration should reach (``within_target``);
    ``tolerance`` the RMS error below which one part (offset, slope, wave) counts as recovered."""

    d_min: float = 0.2
    d_max: float = 3.3
    step: float = 0.01
    pivot: float = 1.5
    target_rmse: float = 0.01
    tolerance: float = 0.005

    def __post_init__(self) -> None:
        if not 0 < self.d_min < self.d_max or not 0 < self.step < self.d_max - self.d_min:
            raise ConfigError(
                f"curve: need 0 < d_min < d_max and 0 < step < d_max - d_min, got d_min="
                f"{self.d_min}, d_max={self.d_max}, step={self.step}"
            )
        if not (self.target_rmse > 0 and self.tolerance > 0):
            raise ConfigError(
                f"curve: target_rmse and tolerance must be > 0, got {self.target_rmse}, "
                f"{self.tolerance}"
            )


@dataclass(frozen=True)
class SelfcalConfig:
    """``slam-ann-selfcal``'s configuration (``configs/selfcal.yaml``; see the module doc).

    ``input``: the log; ``iterations``: the most SLAM -> pairs -> train rounds; ``stop``: when
    to stop before that (``slam_ann.selfcal.convergence.StopRule``); ``corrector``: the model
    the first SLAM run uses (null: raw readings); ``wall`` / ``wall_data``: the wall-calibrated
    comparison; ``sensor``: the simulated sensor for the true curve (null: unknown).
    ``slam``, ``input_opts``: as ``slam-ann-slam``; ``pairs``: which pairs count
    (``slam_ann.selfcal.pairs.PairConfig``); ``submaps``: cast into local maps of short
    stretches of the path instead of the final map (``slam_ann.selfcal.submap.SubmapConfig``);
    ``train``: one ``slam-ann-train`` run per
    iteration (``data.path`` is set per iteration); ``distance_step`` (m): the expected range is
    written rounded to it, so training's per-distance statistics and outlier screen have groups
    to work on (1 mm: an RMS rounding error of 0.3 mm against ~1 cm of noise);
    ``band_quantile``: the corrector's valid band is the ``[q, 1 - q]`` quantiles of the kept
    pairs' readings, so readings outside the distances the run saw walls at pass unchanged
    rather than through the net's extrapolation (0: the laser's band); ``scale``: the length
    reference of the expected ranges, ``odometry`` (divided by the SLAM path's length over the
    odometry's, ``slam_ann.selfcal.scale``, raised to ``scale_step``), ``map`` (the map's own
    scale: stable, but blind to the bias's slope) or ``auto`` (per iteration, odometry where the
    two lengths disagree by more than ``scale_z`` standard errors, ``odometry_scale_std`` being
    the odometry's own length-scale uncertainty: ``slam_ann.selfcal.scale.choose_scale``);
    ``scale_step`` in (0, 1]: how much of the measured scale one iteration removes (the fixed
    point, a path as long as the odometry's, is the same for every step); ``min_pairs``: fewer
    kept pairs is an error. ``seed`` seeds SLAM (and the training split via
    ``train.seed``); ``device``/``backend``/``threads``: SLAM's (training runs on
    ``train.device``); ``previews``: ``map.png`` per iteration; ``progress``: bars.
    """

    input: str = "???"
    out: str = "outputs/selfcal/${now:%Y-%m-%d_%H-%M-%S}"
    iterations: int = 6
    stop: StopRule = field(default_factory=StopRule)
    corrector: str | None = None
    wall: str | None = None
    wall_data: str | None = None
    sensor: SensorConfig | None = None
    slam: GMappingConfig = field(default_factory=GMappingConfig)
    input_opts: InputConfig = field(default_factory=InputConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    submaps: SubmapConfig = field(default_factory=SubmapConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    export: ExportOptions = field(default_factory=ExportOptions)
    curve: CurveOptions = field(default_factory=CurveOptions)
    distance_step: float = 0.001
    band_quantile: float = 0.001
    scale: str = "auto"
    scale_step: float = 1.0
    odometry_scale_std: float = 0.005
    scale_z: float = 3.0
    min_pairs: int = 200
    seed: int = 0
    device: str = "auto"
    backend: str = "auto"
    threads: int | None = None
    previews: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ConfigError(f"iterations must be >= 1, got {self.iterations}")
        require_choice("scale", self.scale, SCALES)
        if not 0 < self.scale_step <= 1:
            raise ConfigError(f"scale_step must be in (0, 1], got {self.scale_step}")
        if not self.odometry_scale_std > 0:
            raise ConfigError(f"odometry_scale_std must be > 0, got {self.odometry_scale_std}")
        if not self.scale_z > 0:
            raise ConfigError(f"scale_z must be > 0, got {self.scale_z}")
        if not 0 <= self.band_quantile < 0.5:
            raise ConfigError(f"band_quantile must be in [0, 0.5), got {self.band_quantile}")
        if not self.distance_step >= 0:
            raise ConfigError(f"distance_step must be >= 0 m, got {self.distance_step}")
        if self.min_pairs < 1:
            raise ConfigError(f"min_pairs must be >= 1, got {self.min_pairs}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or null, got {self.threads}")
        for key, suffixes in (("corrector", MODEL_SUFFIXES), ("wall_data", TABLE_SUFFIXES)):
            value = getattr(self, key)
            if value is not None and Path(value).suffix.lower() not in suffixes:
                raise ConfigError(f"{key}: expected a {'/'.join(suffixes)} file, got {value!r}")
        if self.wall is not None and Path(self.wall).suffix.lower() not in (
            *TABLE_SUFFIXES,
            *MODEL_SUFFIXES,
        ):
            raise ConfigError(
                f"wall: expected a wall-calibration table ({'/'.join(TABLE_SUFFIXES)}) or a "
                f"wall-trained model ({'/'.join(MODEL_SUFFIXES)}), got {self.wall!r}"
            )


def band_cleaning(cfg: SelfcalConfig, laser, span: tuple[float, float] | None = None):
    """``cfg.train`` with the valid band set: the config's, else the laser's, narrowed to
    ``span`` (m) when given. The band becomes the corrector's (readings outside it pass
    unchanged), and a self-calibration table has no simulated sensor block to take it from."""
    c = cfg.train.data.cleaning
    lo = c.range_min if c.range_min is not None else float(laser.range_min)
    hi = c.range_max if c.range_max is not None else float(laser.range_max)
    if span is not None:
        lo, hi = max(lo, span[0]), min(hi, span[1])
    c = dataclasses.replace(c, range_min=lo, range_max=hi)
    return dataclasses.replace(cfg.train, data=dataclasses.replace(cfg.train.data, cleaning=c))
