"""Hydra callbacks of ``slam-ann-train`` (Lightning-free: the multirun's main process stays light).

``SweepSummaryCallback`` is listed under ``hydra.callbacks`` in ``configs/train.yaml``: at the
end of every multirun it runs ``slam_ann_training.sweep.summarise`` on the sweep folder, so
``slam-ann-train -m model.hidden=...`` alone leaves ``summary.csv``, ``mse_vs_hidden.png`` and
``best.ckpt`` behind.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback as HydraCallback
from omegaconf import DictConfig

log = logging.getLogger("slam_ann_training")


class SweepSummaryCallback(HydraCallback):
    """Hydra callback: summarise the sweep folder when a multirun ends."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        from slam_ann_training.sweep import summarise

        folder = Path(config.hydra.sweep.dir)
        try:
            summary = summarise(folder)
        except Exception as err:  # noqa: BLE001 - a summary failure must not hide the runs
            log.error("sweep summary of %s failed: %s", folder, err)
            return
        log.info("sweep summary: %s", summary.get("message", folder))
