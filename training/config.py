"""Typed configuration of ``slam-ann-train``: data, model, optimiser, trainer and the app.

YAML holds the values (``configs/train.yaml`` and the groups ``configs/{data,model,optim,
trainer,sweep}/``); these frozen dataclasses hold their meaning. ``register_schemas`` puts the
app's schema in Hydra's ConfigStore so a typo or a wrong type fails at compose time;
``__post_init__`` rejects what a schema cannot express, naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from slam_ann.errors import ConfigError
from slam_ann.sensor.corrector import FEATURES

OPTIMISERS = ("lm", "adam")
JACOBIANS = ("auto", "closed_form", "autograd")
DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class CleaningConfig:
    """How the calibration table is screened before training (counts land in ``metrics.json``).

    - ``drop_invalid``: drop 0.0 readings (driver dropouts) and readings outside the valid band
      ``[range_min, range_max]`` (m); a None bound comes from the table's sidecar sensor config,
      else the band is open on that side.
    - ``min_valid_fraction``: a distance where fewer than this share of readings are valid is
      dropped whole: the band censors its readings, so the survivors are a biased sample (at
      0.1 m a 0.12 m range_min cuts most of them) that would teach a wrong correction.
    - ``outlier_k``: per distance, drop ``|reading - median| > k * 1.4826 * MAD`` (about k
      standard deviations for Gaussian noise); 0 disables. Uniform outliers (lds01: 0.1 %) are
      not correctable and would dominate the MSE otherwise.
    """

    drop_invalid: bool = True
    range_min: float | None = None
    range_max: float | None = None
    min_valid_fraction: float = 0.9
    outlier_k: float = 5.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_valid_fraction <= 1.0:
            raise ConfigError(
                f"data.cleaning.min_valid_fraction must be in [0, 1], got {self.min_valid_fraction}"
            )
        if self.outlier_k < 0:
            raise ConfigError(f"data.cleaning.outlier_k must be >= 0, got {self.outlier_k}")
        if (
            self.range_min is not None
            and self.range_max is not None
            and not self.range_min < self.range_max
        ):
            raise ConfigError(
                f"data.cleaning.range_min must be < range_max, got {self.range_min} / "
                f"{self.range_max}"
            )


@dataclass(frozen=True)
class DataConfig:
    """Where the calibration readings come from and how they are split.

    ``path``: calibration table (CSV or Parquet, ``slam_ann.io.calibration``). ``heldout_path``:
    readings at distances between the calibration grid points; None takes ``heldout.csv`` next to
    ``path`` if it exists, ``""`` disables. Held-out distances outside the trained distance span
    are dropped when ``heldout_within_span`` (the corrector interpolates, it does not
    extrapolate). The split is MATLAB ``dividerand``'s: a seeded random permutation of the rows,
    ``train_ratio / val_ratio / test_ratio``; ``val_ratio = 0`` disables early stopping.
    """

    path: str = "???"
    heldout_path: str | None = None
    heldout_within_span: bool = True
    train_ratio: float = 0.7
    val_ratio: float = 0.15
    test_ratio: float = 0.15
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)

    def __post_init__(self) -> None:
        ratios = (self.train_ratio, self.val_ratio, self.test_ratio)
        if min(ratios) < 0 or self.train_ratio <= 0 or self.test_ratio <= 0:
            raise ConfigError(
                "data.train_ratio and data.test_ratio must be > 0 and data.val_ratio >= 0, got "
                f"{list(ratios)}"
            )
        if not math.isclose(sum(ratios), 1.0, abs_tol=1e-9):
            raise ConfigError(
                f"data split ratios must sum to 1, got {list(ratios)} = {sum(ratios)}"
            )


@dataclass(frozen=True)
class ModelConfig:
    """The corrector network: ``hidden`` tansig neurons; ``features`` its inputs in order.

    The paper's net takes the reading alone (``[reading]``); ``beam_angle`` (rad) and
    ``intensity`` (needs an ``intensity`` column in the table) are optional extra inputs.
    """

    hidden: int = 20
    features: tuple[str, ...] = ("reading",)

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ConfigError(f"model.hidden must be >= 1, got {self.hidden}")
        feats = tuple(self.features)
        object.__setattr__(self, "features", feats)
        if not feats or feats[0] != "reading" or len(set(feats)) != len(feats):
            raise ConfigError(
                f"model.features must start with 'reading' and be distinct, got {list(feats)}"
            )
        unknown = [f for f in feats if f not in FEATURES]
        if unknown:
            raise ConfigError(f"model.features: unknown {unknown}; choose from {list(FEATURES)}")

    @property
    def num_parameters(self) -> int:
        """``(F + 2) * hidden + 1`` weights and biases."""
        return (len(self.features) + 2) * self.hidden + 1


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser and stopping rules; names as MATLAB ``trainlm``'s where it has them.

    ``name``: ``lm`` (Levenberg-Marquardt, full batch, one step per epoch) or ``adam``
    (first-order baseline, ``batch_size`` mini-batches, learning rate ``lr``).
    Stopping (both): ``epochs``; ``max_fail`` consecutive validation epochs that do not improve
    the best validation MSE by more than the relative ``min_delta`` (0 gives trainlm's rule
    exactly: a fail is any epoch that does not lower it; the default 1e-3 stops once progress
    has stalled, before a net starts memorising the 0.1 m distance grid as a staircase);
    ``time`` (s, None: no limit); ``goal`` (training MSE in m^2).
    LM only: ``mu`` (initial damping), ``mu_dec`` / ``mu_inc`` (after a step that does / does
    not lower the loss), ``mu_max`` (stop), ``min_grad`` (stop at ``‖∇ MSE‖`` in normalised
    units), ``jacobian`` (``closed_form`` for the one-hidden-layer net, ``autograd`` =
    ``torch.func``, ``auto`` picks the closed form).
    """

    name: str = "lm"
    epochs: int = 1000
    max_fail: int = 6
    min_delta: float = 1e-3
    time: float | None = None
    goal: float = 0.0
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7
    jacobian: str = "auto"
    lr: float = 1e-2
    batch_size: int = 1024

    def __post_init__(self) -> None:
        if self.name not in OPTIMISERS:
            raise ConfigError(f"optim.name must be one of {list(OPTIMISERS)}, got {self.name!r}")
        if self.jacobian not in JACOBIANS:
            raise ConfigError(
                f"optim.jacobian must be one of {list(JACOBIANS)}, got {self.jacobian!r}"
            )
        for name in ("epochs", "max_fail", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"optim.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("min_delta", "goal", "min_grad"):
            if getattr(self, name) < 0:
                raise ConfigError(f"optim.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.min_delta < 1:
            raise ConfigError(f"optim.min_delta must be in [0, 1), got {self.min_delta}")
        if self.time is not None and self.time <= 0:
            raise ConfigError(f"optim.time must be > 0 seconds or null, got {self.time}")
        if not (self.mu > 0 and 0 < self.mu_dec < 1 < self.mu_inc and self.mu_max > self.mu):
            raise ConfigError(
                "optim: need mu > 0, 0 < mu_dec < 1 < mu_inc, mu_max > mu; got "
                f"mu={self.mu}, mu_dec={self.mu_dec}, mu_inc={self.mu_inc}, mu_max={self.mu_max}"
            )
        if self.lr <= 0:
            raise ConfigError(f"optim.lr must be > 0, got {self.lr}")


@dataclass(frozen=True)
class TrainerConfig:
    """Lightning trainer and logging settings.

    ``threads``: torch CPU threads (None: torch's default in a single run, 1 per job in a
    multirun so parallel jobs do not oversubscribe the cores). ``tensorboard``: scalars every
    ``log_every_n_epochs`` epochs, figures and hparams under ``<run>/tensorboard``;
    ``figures``: the paper's plots as PNGs under ``<run>/figures``; ``progress``: a one-line
    progress bar on stderr (hidden when stderr is not a terminal).
    """

    threads: int | None = None
    tensorboard: bool = True
    figures: bool = True
    progress: bool = True
    log_every_n_epochs: int = 1

    def __post_init__(self) -> None:
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"trainer.threads must be >= 1 or null, got {self.threads}")
        if self.log_every_n_epochs < 1:
            raise ConfigError(
                f"trainer.log_every_n_epochs must be >= 1, got {self.log_every_n_epochs}"
            )


@dataclass(frozen=True)
class TrainConfig:
    """``slam-ann-train``: fit one range corrector; ``-m`` sweeps (e.g. ``model.hidden``).

    ``out`` is the run folder (the sweep folder under ``-m``). ``device``: ``cpu`` by default
    (the net is tiny and LM solves in float64: a GPU does not pay off), ``cuda`` or ``auto``.
    ``skip_finished``: a run whose ``metrics.json`` was written by the same config and data
    returns at once, so a re-run sweep only redoes what did not finish.
    """

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    seed: int = 0
    device: str = "cpu"
    skip_finished: bool = True
    out: str = "outputs/train/${now:%Y-%m-%d_%H-%M-%S}"

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {list(DEVICES)}, got {self.device!r}")


def register_schemas() -> None:
    """Register ``train_schema`` (the app's schema) in Hydra's ConfigStore."""
    from slam_ann.cli.common import register_schema

    register_schema("train_schema", TrainConfig)
