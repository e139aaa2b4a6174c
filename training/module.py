"""The corrector's ``LightningModule``: LM (trainlm) or Adam, trainlm's stopping rules.

Manual optimisation throughout (``automatic_optimization = False``): with ``optim.name=lm`` one
training step is one trainlm epoch on the whole train split (``LevenbergMarquardt.step`` with
its μ retries); with ``adam`` the steps are mini-batches. After every epoch the module scores the
validation and test splits itself (in m^2; the test split is logged, never used to decide),
keeps the best-validation weights, counts validation fails and stops with a recorded reason:
``max_fail``, ``min_grad``, ``mu_max``, ``goal``, ``time`` or ``epochs``. ``restore_best`` puts
the best-validation weights back.
"""

from __future__ import annotations

import contextlib
import math
import signal
import time
from collections.abc import Iterator
from typing import Any

import lightning as L
import torch

from slam_ann.cli.common import Terminated, progress
from slam_ann.errors import ConfigError
from slam_ann.sensor.corrector import RangeCorrector
from slam_ann_training.config import OptimConfig
from slam_ann_training.optim import LevenbergMarquardt
from slam_ann_training.optim import jacobian as compute_jacobian

#: Nguyen-Widrow scale factor (MATLAB initnw): ``magw = 0.7 * S^(1/R)``.
NW_FACTOR = 0.7


@torch.no_grad()
def nguyen_widrow_(model: RangeCorrector, generator: torch.Generator) -> RangeCorrector:
    """Initialise in place as MATLAB ``initnw`` does, for inputs normalised to [-1, 1].

    Hidden layer (``S = hidden`` tansig neurons, ``R = F`` inputs): rows of uniform [-1, 1]
    weights scaled to norm ``magw = 0.7 S^(1/R)``, biases ``magw * linspace(-1, 1, S) *
    sign(w[:, 0])`` so the neurons' active regions tile the input range (Nguyen & Widrow 1990).
    Output layer (purelin): uniform [-1, 1] weights and bias, as initnw falls back to ``rands``.
    """
    S, R = model.hidden.weight.shape
    dt = model.hidden.weight.dtype
    magw = NW_FACTOR * S ** (1.0 / R)
    w = torch.rand(S, R, generator=generator, dtype=torch.float64) * 2 - 1
    w = magw * w / w.norm(dim=1, keepdim=True).clamp_min(1e-12)
    b = (
        magw * torch.linspace(-1, 1, S, dtype=torch.float64) * torch.sign(w[:, 0])
        if S > 1
        else (torch.zeros(1, dtype=torch.float64))
    )
    model.hidden.weight.copy_(w.to(dt))
    model.hidden.bias.copy_(b.to(dt))
    model.output.weight.copy_(
        (torch.rand(1, S, generator=generator, dtype=torch.float64) * 2 - 1).to(dt)
    )
    model.output.bias.copy_(
        (torch.rand(1, generator=generator, dtype=torch.float64) * 2 - 1).to(dt)
    )
    return model


class RangeCorrectorModule(L.LightningModule):
    """Trains a float64 ``RangeCorrector`` (``self.model``).

    ``optim`` is an ``OptimConfig`` as a plain dict (hyperparameters stay plain so the checkpoint
    loads with ``weights_only=True``). Call ``set_normalisation`` with the train split before
    ``fit``; the datamodule must be a ``CalibrationDataModule``.
    """

    def __init__(
        self,
        hidden: int,
        features: list[str] | tuple[str, ...] = ("reading",),
        optim: dict[str, Any] | None = None,
        seed: int = 0,
        profile: str = "unknown",
        unit: int = 0,
    ):
        super().__init__()
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.optim_cfg = OptimConfig(**(optim or {}))
        self.model = RangeCorrector(hidden, tuple(features), dtype=torch.float64)
        g = torch.Generator().manual_seed(int(seed))
        nguyen_widrow_(self.model, g)
        self.history: list[dict[str, float]] = []
        self.best_val = math.inf
        self.best_epoch = 0
        self.best_state: dict[str, torch.Tensor] | None = None
        self.fails = 0
        self.stop_reason: str | None = None
        self.fit_time_s = 0.0
        self._t0 = 0.0
        self._cache: dict[str, torch.Tensor] = {}
        self._eval: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        self._epoch_log: dict[str, float] = {}
        #: TensorBoard scalars every this many epochs (set from trainer.log_every_n_epochs).
        self.log_every_n_epochs = 1

    # ------------------------------------------------------------------ setup
    def set_normalisation(self, x: torch.Tensor, d: torch.Tensor) -> None:
        """mapminmax ranges from the train split: ``x (M, F)`` features, ``d (M,)`` targets (m)."""
        self.model.set_normalisation(x.to(torch.float64), d.to(torch.float64))

    def configure_optimizers(self):
        o = self.optim_cfg
        if o.name == "lm":
            return LevenbergMarquardt(
                self.model.parameters(),
                mu=o.mu,
                mu_dec=o.mu_dec,
                mu_inc=o.mu_inc,
                mu_max=o.mu_max,
                min_grad=o.min_grad,
            )
        return torch.optim.Adam(self.model.parameters(), lr=o.lr)

    def on_fit_start(self) -> None:
        dm = self.trainer.datamodule
        if dm is None or not hasattr(dm, "data"):
            raise ConfigError(
                "RangeCorrectorModule.fit needs a CalibrationDataModule (trainer.fit(module, "
                "datamodule=...)): it scores the validation and test splits itself every epoch"
            )
        for name in ("val", "test"):
            split = getattr(dm.data, name)
            if len(split):
                self._eval[name] = tuple(t.to(self.device) for t in split.tensors())
        self._t0 = time.perf_counter()
        if "val" in self._eval:
            self.best_val = self.mse(*self._eval["val"])
            self.best_state = self._snapshot()

    # ------------------------------------------------------------------ evaluation
    @torch.no_grad()
    def mse(self, x: torch.Tensor, d: torch.Tensor) -> float:
        """Corrected MSE (m^2) of ``x (M, F)`` against ``d (M,)``."""
        return float((self.model(x) - d).square().mean())

    def _snapshot(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in self.model.state_dict().items()}

    def restore_best(self) -> None:
        """Put the best-validation weights back (no-op without a validation split)."""
        if self.best_state is not None:
            self.model.load_state_dict(self.best_state)

    # ------------------------------------------------------------------ training
    def _normalised(self, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # The full-batch loader hands the same tensors every epoch: normalise them once.
        if self._cache.get("src") is not x:
            self._cache = {
                "src": x,
                "xn": self.model.normalise_input(x),
                "tn": self.model.normalise_target(d),
            }
        return self._cache["xn"], self._cache["tn"]

    def training_step(self, batch, batch_idx):
        x, d = batch
        if self.optim_cfg.name == "lm":
            return self._lm_step(*self._normalised(x, d))
        return self._adam_step(x, d)

    def _lm_step(self, xn: torch.Tensor, tn: torch.Tensor) -> None:
        opt = self.optimizers(use_pl_optimizer=False)
        method = self.optim_cfg.jacobian

        def closure(jacobian: bool = False):
            # trainlm's error e = t - y (normalised units), with dy/dθ when asked.
            if jacobian:
                y, J = compute_jacobian(self.model, xn, method)
                return tn - y, J
            with torch.no_grad():
                return tn - self.model.forward_normalised(xn)

        step = opt.step(closure)
        scale2 = self.model.target_scale**2
        self._epoch_log = {
            "train/mse": step.new_loss * scale2,
            "lm/mu": step.mu,
            "lm/grad_norm": step.grad_norm,
            "lm/trials": float(step.trials),
        }
        if step.stop is not None:
            self.stop_reason = step.stop
            self.trainer.should_stop = True

    def _adam_step(self, x: torch.Tensor, d: torch.Tensor) -> None:
        opt = self.optimizers()
        xn, tn = self.model.normalise_input(x), self.model.normalise_target(d)
        loss = (self.model.forward_normalised(xn) - tn).square().mean()
        opt.zero_grad()
        self.manual_backward(loss)
        grad = torch.linalg.vector_norm(
            torch.cat([p.grad.reshape(-1) for p in self.model.parameters()])
        )
        opt.step()
        n = x.shape[0]
        acc = self._epoch_log
        acc["_sse"] = acc.get("_sse", 0.0) + float(loss.detach()) * n * self.model.target_scale**2
        acc["_n"] = acc.get("_n", 0.0) + n
        acc["adam/grad_norm"] = float(grad)

    def on_train_epoch_start(self) -> None:
        self._epoch_log = {}

    def on_train_epoch_end(self) -> None:
        o = self.optim_cfg
        row = dict(self._epoch_log)
        if "_sse" in row:
            row["train/mse"] = row.pop("_sse") / row.pop("_n")
        epoch = self.current_epoch + 1
        if "val" in self._eval:
            val = self.mse(*self._eval["val"])
            row["val/mse"] = val
            if val < self.best_val * (1.0 - o.min_delta):
                self.fails = 0
            elif val > self.best_val or o.min_delta > 0:
                self.fails += 1
            if val < self.best_val:
                self.best_val, self.best_epoch, self.best_state = val, epoch, self._snapshot()
        if "test" in self._eval:
            row["test/mse"] = self.mse(*self._eval["test"])
        elapsed = time.perf_counter() - self._t0
        self.fit_time_s = elapsed
        if self.stop_reason is None:
            if "val" in self._eval and self.fails >= o.max_fail:
                self.stop_reason = "max_fail"
            elif row.get("train/mse", math.inf) <= o.goal:
                self.stop_reason = "goal"
            elif o.time is not None and elapsed >= o.time:
                self.stop_reason = "time"
            if self.stop_reason is not None:
                self.trainer.should_stop = True
        if self.trainer.logger is not None and epoch % self.log_every_n_epochs == 0:
            self.trainer.logger.log_metrics(row, step=epoch)
        self.history.append({"epoch": epoch, **row})

    def on_train_end(self) -> None:
        self.fit_time_s = time.perf_counter() - self._t0
        if self.stop_reason is None:
            self.stop_reason = "epochs"

    # ------------------------------------------------------------------ eval loops
    def validation_step(self, batch, batch_idx, dataloader_idx: int = 0):
        x, d = batch
        name = self.trainer.datamodule.eval_names[dataloader_idx]
        self.log(f"{name}/mse", self.mse(x, d), add_dataloader_idx=False, batch_size=d.shape[0])

    def test_step(self, batch, batch_idx, dataloader_idx: int = 0):
        x, d = batch
        name = self.trainer.datamodule.test_names[dataloader_idx]
        self.log(f"{name}/mse", self.mse(x, d), add_dataloader_idx=False, batch_size=d.shape[0])

    # ------------------------------------------------------------------ checkpoint
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # A Lightning-free copy of the corrector (float32 weights + info) for load_corrector.
        checkpoint["range_corrector"] = self.model.payload()
        checkpoint["training"] = {
            "stop_reason": self.stop_reason,
            "best_epoch": self.best_epoch,
            "epochs": len(self.history),
            "fit_time_s": self.fit_time_s,
        }


class EpochProgress(L.Callback):
    """A tqdm bar over epochs with the latest train/val MSE and μ (refreshed sparsely)."""

    def __init__(self, total: int, desc: str = "train", enabled: bool = True):
        self.total, self.desc, self.enabled = total, desc, enabled
        self.bar = None

    def on_train_start(self, trainer, pl_module) -> None:
        if self.enabled:
            self.bar = progress(total=self.total, desc=self.desc, unit="epoch", disable=None)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        if self.bar is None or not pl_module.history:
            return
        h = pl_module.history[-1]
        post = {k.split("/")[0]: f"{v:.3g}" for k, v in h.items() if k.endswith("/mse")}
        if "lm/mu" in h:
            post["mu"] = f"{h['lm/mu']:.0e}"
        self.bar.set_postfix(post, refresh=False)
        self.bar.update(1)

    def on_train_end(self, trainer, pl_module) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class InterruptKeeper(L.Callback):
    """Give an interrupt during ``Trainer.fit`` back to the caller.

    Lightning catches ``KeyboardInterrupt`` in ``fit`` (Ctrl-C, and SIGTERM, which the apps raise
    as ``Terminated``), shuts down and calls ``sys.exit(1)``; without a handler of ours, its own
    SIGTERM handler ends ``fit`` with ``SIGTERMException``, a ``SystemExit`` with no status (0).
    Either would end the app without its interrupt line and with the wrong exit status.
    ``with keeper.kept(): trainer.fit(...)`` raises the interrupt itself instead
    (``lightning.pytorch.trainer.call._call_and_handle_interrupt``)."""

    def __init__(self) -> None:
        self.caught: BaseException | None = None

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        self.caught = exception

    @contextlib.contextmanager
    def kept(self) -> Iterator[None]:
        """Run the block (``trainer.fit``); a ``SystemExit`` after an interrupt re-raises it."""
        try:
            from lightning.pytorch.utilities.exceptions import SIGTERMException
        except ImportError:  # a Lightning without it does not end fit on SIGTERM
            SIGTERMException = ()  # noqa: N806 - isinstance(x, ()) is False
        try:
            yield
        except SystemExit:
            if isinstance(self.caught, KeyboardInterrupt):
                raise self.caught from None
            if isinstance(self.caught, SIGTERMException):
                raise Terminated(signal.SIGTERM) from None
            raise
