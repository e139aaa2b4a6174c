"""``slam-ann-export``: a trained corrector checkpoint -> a checked ONNX file for the robot.

    slam-ann-export checkpoint=runs/h20/model.ckpt out=model.onnx
    slam-ann-export checkpoint=runs/width/best.ckpt out=model.onnx     (the best of a sweep)
    slam-ann-export checkpoint=runs/width out=model.onnx               (a folder: its best.ckpt)
    slam-ann-export checkpoint="'runs/width/model.hidden=20/model.ckpt'" out=h20.onnx
    slam-ann-export checkpoint=runs/h20/model.ckpt out=model.onnx device=auto  (parity on a GPU)

(Hydra reads ``=`` in a value as an override: quote a path holding one, as in the last line.)

Writes ``out`` (and ``<out stem>.json``: metadata, parity, sha256) only when ``onnx.checker``,
the runtime's contract check and the parity check against the torch model all pass; otherwise
prints why on one line and exits 1. Options: ``configs/export.yaml`` / ``export.config``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from slam_ann.cli.common import cli_entry, register_schema, run_app, to_object
from slam_ann.errors import ConfigError, ModelFileError
from slam_ann.io.atomic import check_output_file
from slam_ann_export.config import ExportConfig

register_schema("export_schema", ExportConfig)

#: What a folder given as ``checkpoint`` is searched for, in order (sweep first, then a run).
CHECKPOINT_NAMES = ("best.ckpt", "model.ckpt")


def resolve_checkpoint(path: str | Path) -> Path:
    """``path`` itself, or for a folder its ``best.ckpt`` (sweep) or ``model.ckpt`` (run);
    raises ``ModelFileError`` when there is none."""
    path = Path(path)
    if path.is_dir():
        for name in CHECKPOINT_NAMES:
            if (path / name).is_file():
                return path / name
        raise ModelFileError(
            f"{path}: folder holds none of {list(CHECKPOINT_NAMES)}; pass a checkpoint file "
            "(run slam-ann-sweep-summary on a sweep folder to make best.ckpt)"
        )
    if not path.is_file():
        raise ModelFileError(f"{path}: checkpoint not found")
    return path


def export(cfg: DictConfig):
    """The app's body: load the checkpoint, export, check, write; returns the ``ExportResult``."""
    if OmegaConf.is_missing(cfg, "checkpoint"):
        raise ConfigError(
            "checkpoint is required: slam-ann-export checkpoint=<run>/model.ckpt out=model.onnx"
        )
    c: ExportConfig = to_object(cfg)
    ckpt = resolve_checkpoint(c.checkpoint)
    check_output_file(c.out, "out")  # before the export's work, not at its last step

    from slam_ann.sensor.corrector import load_corrector
    from slam_ann_export.onnx_export import export_corrector

    model = load_corrector(ckpt)
    res = export_corrector(
        model,
        c.out,
        checkpoint=ckpt,
        opset=c.opset,
        tolerance=c.tolerance,
        parity_readings=c.parity_readings,
        parity_margin=c.parity_margin,
        seed=c.seed,
        fold=c.fold,
        sidecar=c.sidecar,
        device=c.device,
    )
    m = res.metadata
    side = f" + {res.sidecar.name}" if res.sidecar else ""
    print(
        f"wrote {res.path}{side} from {ckpt}: H={m['hidden']}, features {m['features']}, "
        f"band [{m['range_min']}, {m['range_max']}] m, {len(res.nodes)} nodes, opset "
        f"{res.opset}; parity max |onnxruntime - torch| = {res.parity.max_abs_diff:.2e} m over "
        f"{res.parity.n} readings (tolerance {res.parity.tolerance:g} m) on {res.parity.device} / "
        f"{res.parity.provider}"
    )
    return res


_task = run_app(export)


@cli_entry
@hydra.main(version_base=None, config_path="pkg://slam_ann_configs", config_name="export")
def main(cfg: DictConfig) -> None:
    """Console entry point (``slam-ann-export``)."""
    _task(cfg)


if __name__ == "__main__":
    main()
