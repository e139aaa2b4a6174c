"""One training run of a range corrector: train, evaluate, write the run folder; resumable.

``run_training`` writes into its folder: ``model.ckpt`` (Lightning checkpoint with the
best-validation weights, loadable without Lightning by
``slam_ann.sensor.corrector.load_corrector``), ``config.yaml`` (resolved), ``metrics.json``
(written last: it marks the run finished; ``slam_ann.jsonio``: non-finite numbers are null),
``figures/*.png`` and ``tensorboard/``. A folder whose ``metrics.json`` was made by the same
config and data (``fingerprint``) is skipped with ``skip_finished``. ``slam-ann-train`` and the
pipeline's sweep stage call it; Lightning is imported only inside it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import shutil
import time
import warnings
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from slam_ann.cli.runs import FAILED
from slam_ann.device import resolve_device
from slam_ann.io.atomic import atomic_path, write_text_atomic
from slam_ann.io.calibration import CalibrationTable
from slam_ann.jsonio import write_json
from slam_ann.sensor.corrector import CorrectorInfo
from slam_ann_training.config import TrainConfig

log = logging.getLogger("slam_ann_training")

METRICS = "metrics.json"
CHECKPOINT = "model.ckpt"
#: Config sections that change how a run is shown or scheduled, not what it computes.
NOT_FINGERPRINTED = ("out", "trainer", "skip_finished")
#: Lightning warnings that are expected here (full-batch loaders in the main process).
QUIET_WARNINGS = (
    r".*does not have many workers.*",
    r".*GPU available but not used.*",
    r".*smaller than the logging interval.*",
    r".*`training_step` returned `None`.*",
    r".*Total length of .* across ranks is zero.*",
    r".*You defined a `validation_step` but have no `val_dataloader`.*",
    r".*isinstance\(treespec, LeafSpec\).*",
)


def quiet_lightning() -> None:
    """Lightning logs at WARNING and without its expected warnings; ours stay one line each."""
    for name in ("lightning", "lightning.pytorch", "lightning.fabric", "pytorch_lightning"):
        logging.getLogger(name).setLevel(logging.WARNING)
    for pattern in QUIET_WARNINGS:
        warnings.filterwarnings("ignore", message=pattern)


def _file_digest(path: str | None) -> str | None:
    if not path or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fingerprint(cfg: TrainConfig) -> str:
    """Hash of what a run computes: the config (less ``out``/``trainer``) and the data files."""
    d = dataclasses.asdict(cfg)
    for k in NOT_FINGERPRINTED:
        d.pop(k, None)
    heldout = cfg.data.heldout_path
    if heldout is None and cfg.data.path != "???":
        cand = Path(cfg.data.path).with_name("heldout.csv")
        heldout = str(cand) if cand.is_file() else None
    d["_files"] = {"data": _file_digest(cfg.data.path), "heldout": _file_digest(heldout)}
    blob = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def finished_metrics(run_dir: Path, fp: str) -> dict[str, Any] | None:
    """The run folder's metrics if it holds a finished run with fingerprint ``fp``, else None."""
    path = run_dir / METRICS
    if not path.is_file() or not (run_dir / CHECKPOINT).is_file():
        return None
    try:
        metrics = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return metrics if metrics.get("config_hash") == fp else None


def _accelerator(device: str) -> str:
    # Lightning's name for the device resolve_device picks (auto: CUDA when torch sees one).
    return "gpu" if resolve_device(device).startswith("cuda") else "cpu"


def run_training(
    cfg: TrainConfig,
    run_dir: str | Path,
    *,
    table: CalibrationTable | None = None,
    heldout: CalibrationTable | None = None,
    resolved_yaml: str | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    """Train, evaluate and write one run into ``run_dir``; returns its metrics dict.

    ``table``/``heldout`` (optional) replace reading ``cfg.data.path``/``heldout_path``.
    ``threads`` overrides ``cfg.trainer.threads``. Raises ``DataError``/``LogFormatError``/
    ``ConfigError`` before training starts when the inputs are unusable.
    """
    from slam_ann_training.data import prepare_data

    quiet_lightning()
    t_start = time.perf_counter()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    fp = fingerprint(cfg) if table is None else None
    if fp is not None and cfg.skip_finished:
        done = finished_metrics(run_dir, fp)
        if done is not None:
            log.info("%s: skipped: finished (same config and data)", run_dir)
            return {**done, "skipped": True}
    # This run will replace model.ckpt: an old metrics.json must not outlive it, or a run killed
    # between the two writes would leave the old config's claim beside the new weights.
    (run_dir / METRICS).unlink(missing_ok=True)
    n_threads = threads if threads is not None else cfg.trainer.threads
    if n_threads is not None:
        torch.set_num_threads(n_threads)

    # Bad input fails here, before Lightning is even imported.
    data = prepare_data(cfg.data, cfg.model, cfg.seed, table=table, heldout=heldout)

    import lightning as L
    from lightning.pytorch.loggers import TensorBoardLogger

    from slam_ann_training.datamodule import CalibrationDataModule
    from slam_ann_training.figures import close_figures, make_figures, save_figures
    from slam_ann_training.metrics import evaluate
    from slam_ann_training.module import EpochProgress, InterruptKeeper, RangeCorrectorModule

    quiet_lightning()  # again: importing Lightning sets its loggers back to INFO
    lm = cfg.optim.name == "lm"
    module = RangeCorrectorModule(
        hidden=cfg.model.hidden,
        features=list(cfg.model.features),
        optim=dataclasses.asdict(cfg.optim),
        seed=cfg.seed,
        profile=data.profile,
        unit=data.unit,
    )
    module.log_every_n_epochs = cfg.trainer.log_every_n_epochs
    module.set_normalisation(*data.train.tensors())
    dm = CalibrationDataModule(
        data, batch_size=None if lm else cfg.optim.batch_size, seed=cfg.seed + 1
    )

    tb_dir = run_dir / "tensorboard"
    if tb_dir.exists():
        shutil.rmtree(tb_dir)  # a re-run replaces, it does not append to, the old curves
    logger = (
        TensorBoardLogger(
            save_dir=str(run_dir), name="tensorboard", version="", default_hp_metric=False
        )
        if cfg.trainer.tensorboard
        else False
    )
    interrupts = InterruptKeeper()
    trainer = L.Trainer(
        accelerator=_accelerator(cfg.device),
        devices=1,
        max_epochs=cfg.optim.epochs,
        logger=logger,
        callbacks=[
            EpochProgress(
                cfg.optim.epochs, f"H={cfg.model.hidden} {cfg.optim.name}", cfg.trainer.progress
            ),
            interrupts,
        ],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        limit_val_batches=0,
        log_every_n_steps=1,
        default_root_dir=str(run_dir),
    )
    with interrupts.kept():
        trainer.fit(module, datamodule=dm)
    module.restore_best()
    model = module.model

    metrics = evaluate(model, data)
    model.info = CorrectorInfo(
        hidden=cfg.model.hidden,
        features=tuple(cfg.model.features),
        profile=data.profile,
        unit=data.unit,
        range_min=data.band[0],
        range_max=data.band[1],
        train_mse=metrics["train"]["corrected_mse"],
        val_mse=metrics["val"]["corrected_mse"] if metrics["val"] else None,
        test_mse=metrics["test"]["corrected_mse"],
        test_raw_mse=metrics["test"]["raw_mse"],
        heldout_mse=metrics["heldout"]["corrected_mse"] if metrics["heldout"] else None,
        heldout_raw_mse=metrics["heldout"]["raw_mse"] if metrics["heldout"] else None,
        extra={"optim": cfg.optim.name, "seed": cfg.seed, "source": data.source},
    )

    if cfg.trainer.figures or cfg.trainer.tensorboard:
        figs = make_figures(model, data, metrics, module.history)
        if cfg.trainer.figures:
            save_figures(figs, run_dir / "figures")
        if logger:
            for name, fig in figs.items():
                logger.experiment.add_figure(
                    f"figures/{name}", fig, global_step=len(module.history)
                )
        close_figures(figs)

    with atomic_path(run_dir / CHECKPOINT, suffix=".ckpt") as tmp:
        trainer.save_checkpoint(tmp)
    if resolved_yaml is None:
        resolved_yaml = OmegaConf.to_yaml(OmegaConf.structured(cfg))
    write_text_atomic(run_dir / "config.yaml", resolved_yaml)

    last = module.history[-1] if module.history else {}
    result = {
        "train": metrics["train"],
        "val": metrics["val"],
        "test": metrics["test"],
        "heldout": metrics["heldout"],
        "noise_floor": metrics["noise_floor"],
        "per_distance": metrics["per_distance"],
        "heldout_per_distance": metrics["heldout_per_distance"],
        "epochs": len(module.history),
        "best_epoch": module.best_epoch,
        "stop_reason": module.stop_reason,
        "final_mu": last.get("lm/mu"),
        "final_grad_norm": last.get("lm/grad_norm", last.get("adam/grad_norm")),
        "fit_time_s": module.fit_time_s,
        "history": module.history,
        "wall_time_s": time.perf_counter() - t_start,
        "hidden": cfg.model.hidden,
        "num_parameters": model.num_parameters,
        "features": list(cfg.model.features),
        "optim": cfg.optim.name,
        "seed": cfg.seed,
        "profile": data.profile,
        "unit": data.unit,
        "cleaning": data.cleaning,
        "heldout_cleaning": data.heldout_cleaning,
        "data": {"path": data.source, "heldout_path": data.heldout_source},
        "notes": data.notes,
        "threads": torch.get_num_threads(),
        "config_hash": fp,
    }
    if logger:
        hp = {
            "hidden": cfg.model.hidden,
            "optim": cfg.optim.name,
            "seed": cfg.seed,
            "features": ",".join(cfg.model.features),
            "profile": data.profile,
            "mu": cfg.optim.mu,
            "lr": cfg.optim.lr,
            "max_fail": cfg.optim.max_fail,
            "min_delta": cfg.optim.min_delta,
        }
        hp_metrics = {
            "hp/test_corrected_mse": result["test"]["corrected_mse"],
            "hp/test_raw_mse": result["test"]["raw_mse"],
            "hp/val_corrected_mse": (result["val"] or {}).get("corrected_mse", math.nan),
            "hp/heldout_corrected_mse": (result["heldout"] or {}).get("corrected_mse", math.nan),
            "hp/heldout_raw_mse": (result["heldout"] or {}).get("raw_mse", math.nan),
            "hp/epochs": float(result["epochs"]),
            "hp/fit_time_s": result["fit_time_s"],
        }
        logger.log_hyperparams(hp, metrics=hp_metrics)
        logger.finalize("success")
    result["wall_time_s"] = time.perf_counter() - t_start
    write_json(run_dir / METRICS, result)
    (run_dir / FAILED).unlink(missing_ok=True)
    log.info("%s", summary_line(result, run_dir))
    return result


def summary_line(m: dict[str, Any], run_dir: Path | str = "") -> str:
    """One line: test/held-out raw and corrected MSE, epochs, stop reason, time."""
    held = m.get("heldout")
    held_s = f", heldout {held['corrected_mse']:.3e} (raw {held['raw_mse']:.3e})" if held else ""
    floor = m.get("noise_floor")
    floor_s = f", {floor['test_ratio']:.3f} x noise" if floor else ""
    return (
        f"{run_dir}: H={m['hidden']} {m['optim']}: test MSE {m['test']['corrected_mse']:.3e} m² "
        f"(raw {m['test']['raw_mse']:.3e}{floor_s}){held_s}; {m['epochs']} epochs "
        f"({m['stop_reason']}), {m['fit_time_s']:.2f} s fit"
    )
