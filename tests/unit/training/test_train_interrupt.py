"""An interrupted training run: the interrupt reaches the app, and no finished claim outlives it.

Lightning catches ``KeyboardInterrupt`` in ``fit`` and calls ``sys.exit(1)``; on SIGTERM alone it
ends ``fit`` with a ``SystemExit`` of status 0. ``InterruptKeeper`` gives the caller the
interrupt back, so the apps print their one interrupt line and exit 130 / 143.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal

import pytest
import torch

from slam_ann.cli.common import Terminated, interrupt_handlers
from slam_ann.io.calibration import write_calibration_table
from slam_ann.sensor.corrector import load_corrector
from slam_ann_training import run as run_module
from slam_ann_training.config import (
    DataConfig,
    ModelConfig,
    OptimConfig,
    TrainConfig,
    TrainerConfig,
)
from slam_ann_training.run import CHECKPOINT, fingerprint, finished_metrics, run_training
from slam_ann_training.synthetic import grid, load_sensor_profile, wall_table

L = pytest.importorskip("lightning")


class _SignalsItself(L.LightningModule):
    """One parameter; its first training step sends ``signum`` to this process."""

    def __init__(self, signum: int):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.signum = signum

    def training_step(self, batch, batch_idx):
        # Lightning's own SIGTERM handler is in place during fit: without it the kill would end
        # the test process, so refuse rather than send.
        assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None)
        os.kill(os.getpid(), self.signum)
        return ((self.w - batch[0]) ** 2).mean()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)

    def train_dataloader(self):
        data = torch.utils.data.TensorDataset(torch.ones(4, 1))
        return torch.utils.data.DataLoader(data, batch_size=2)


def _fit(signum: int) -> None:
    from slam_ann_training.module import InterruptKeeper

    run_module.quiet_lightning()
    keeper = InterruptKeeper()
    trainer = L.Trainer(
        accelerator="cpu", max_epochs=1, logger=False, callbacks=[keeper],
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
    )  # fmt: skip
    with keeper.kept():
        trainer.fit(_SignalsItself(signum))


@pytest.mark.parametrize(
    "signum, handlers, raised",
    [
        (signal.SIGTERM, True, Terminated),
        (signal.SIGINT, True, KeyboardInterrupt),
        (signal.SIGTERM, False, Terminated),  # Lightning's SIGTERMException, status 0
    ],
    ids=["SIGTERM", "SIGINT", "SIGTERM-lightning-alone"],
)
def test_an_interrupt_in_fit_reaches_the_caller_not_sys_exit(signum, handlers, raised):
    saved = signal.getsignal(signal.SIGTERM)
    with pytest.raises(raised) as caught:
        if handlers:
            with interrupt_handlers():
                _fit(signum)
        else:
            _fit(signum)
    assert signal.getsignal(signal.SIGTERM) == saved
    if raised is Terminated:
        assert caught.value.signum == signal.SIGTERM
    else:
        assert not isinstance(caught.value, Terminated)


def _weights(run_dir) -> list[list[float]]:
    return [p.flatten().tolist() for p in load_corrector(run_dir / CHECKPOINT).parameters()]


def test_a_run_killed_before_its_metrics_leaves_no_claim_for_the_old_weights(tmp_path, monkeypatch):
    sensor = load_sensor_profile("lds01")
    table = wall_table(sensor, grid(0.2, 2.0, 0.2), 40, torch.Generator().manual_seed(0))
    data = write_calibration_table(table, tmp_path / "calibration.csv")
    quiet = TrainerConfig(tensorboard=False, figures=False, progress=False)
    first = TrainConfig(
        data=DataConfig(path=str(data), heldout_path=""), model=ModelConfig(hidden=2),
        optim=OptimConfig(epochs=3), trainer=quiet,
    )  # fmt: skip
    run_dir = tmp_path / "run"
    run_training(first, run_dir)
    assert finished_metrics(run_dir, fingerprint(first)) is not None
    old_weights = _weights(run_dir)

    def killed(path, obj):  # the kill lands after model.ckpt, before metrics.json
        raise KeyboardInterrupt

    monkeypatch.setattr(run_module, "write_json", killed)
    other = dataclasses.replace(first, optim=OptimConfig(epochs=4))
    with pytest.raises(KeyboardInterrupt):
        run_training(other, run_dir)
    assert _weights(run_dir) != old_weights
    # The first config's metrics.json went before the new weights came: nothing claims them.
    assert finished_metrics(run_dir, fingerprint(first)) is None
    monkeypatch.undo()
    again = run_training(first, run_dir)
    assert not again.get("skipped") and _weights(run_dir) == old_weights
    assert json.loads((run_dir / "metrics.json").read_text())["epochs"] == again["epochs"]
