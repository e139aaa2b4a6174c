"""Typed trial/condition/report results, report.md / report.json / figures, and their check.

Every map number of a trial is computed from the map *read back from disk* (the map_server PGM +
YAML that SLAM saved, through ``slam_ann.io.map_server.read_map``), never from in-memory
probabilities, so ``verify_report`` can recompute each MapScore from the saved maps and the stored
alignment and compare it with report.json and report.md.

report.json layout (the contract the evaluate CLI and summaries read)::

    {"schema": "slam_ann.eval.report/1", "truth_map": ..., "config": {...}, "conventions": {...},
     "metadata": {...},
     "ground_truth": {"mode", "source", "cells": {"known", "free", "occupied"}, ...},
     "conditions": {"<condition>": {
         "n_trials": K,
         "mapscore": {"overall": {"mean", "std", "n"}, "free": {...}, "occupied": {...}},
         "coverage": {"overall": {"mean", "std", "n"}, "free": {...}, "occupied": {...}},
         "loop_closures": {"closed": k, "total": K', "not_applicable": K - K'},
         "ate_rmse": {"mean", "std", "n"}, "occupied_f1": {"mean", "std", "n"},
         "trials": [{"name", "seed", "map_yaml", "mapscore": {"overall", "free", "occupied", ...},
                     "coverage": {"overall", "free", "occupied", "known_*", "n_*"},
                     "alignment", "occupancy", "ate", "rpe", "relations", "loop_closure",
                     "extra"}, ...]}}}

Conditions are usually ``without_corrector`` and ``with_corrector`` (listed in that order when
present). ``std`` is the sample standard deviation over trials (ddof 1; ``null`` for one trial);
NaN values are ``null`` and skipped in the statistics. Map paths are stored relative to the report
folder. ``ground_truth`` says which truth the maps were scored against (``mode``: ``observed``,
``observed_processed``, ``raster``, ``map``; ``"not recorded"`` in a report made without it), and
every MapScore comes with its coverage (``slam_ann.eval.coverage``): the fraction of the truth's
known cells that the estimate knows, which tells a map that is wrong from one that saw less.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slam_ann.errors import DataError, LogFormatError, SlamAnnError
from slam_ann.eval.align import Alignment, align_maps, alignment_from_initial_pose, score_alignment
from slam_ann.eval.config import EvalConfig
from slam_ann.eval.coverage import Coverage, coverage
from slam_ann.eval.loop_closure import LoopClosureResult, loop_closure
from slam_ann.eval.map_score import (
    MapScore,
    estimate_values,
    map_score,
    resample_to_grid,
    truth_values,
)
from slam_ann.eval.map_score import conventions as mapscore_conventions
from slam_ann.eval.occupancy_metrics import OccupancyMetrics, occupancy_metrics
from slam_ann.eval.trajectory_metrics import (
    AteResult,
    Relations,
    RelativeError,
    ate,
    relations_error,
    rpe,
)
from slam_ann.grid.spec import OccupancyMap
from slam_ann.io.atomic import atomic_path, write_text_atomic
from slam_ann.trajectory import Trajectory

SCHEMA = "slam_ann.eval.report/1"
GT_NOT_RECORDED = "not recorded"
CONDITION_ORDER = ("without_corrector", "with_corrector")
MAPSCORE_KEYS = ("overall", "free", "occupied")
# Absolute tolerance when verify_report compares a recomputed MapScore with report.json: the same
# arithmetic on the same files, so only float summation order may differ.
VERIFY_ATOL = 1e-9

MapLoader = Callable[[Path], OccupancyMap]


def default_load_map(yaml_path: Path) -> OccupancyMap:
    """Read a map_server map (YAML + PGM) through ``slam_ann.io.map_server.read_map``."""
    from slam_ann.io.map_server import read_map

    return read_map(yaml_path)


def _stats(values) -> dict:
    v = np.array([x for x in values if x is not None and not math.isnan(x)], dtype=np.float64)
    if len(v) == 0:
        return {"mean": None, "std": None, "n": 0}
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if len(v) > 1 else None,
        "n": int(len(v)),
    }


def _opt_to_json(obj):
    return None if obj is None else obj.to_json()


def _clean(obj):
    # JSON has no NaN/inf: write them as null (the from_json readers turn null back into NaN).
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class TrialResult:
    """Everything measured on one SLAM trial. Optional parts are ``None`` when not measured.

    ``map_yaml``: the saved estimate map the map numbers were computed from (map_server YAML).
    """

    name: str
    mapscore: MapScore
    seed: int | None = None
    map_yaml: str | None = None
    alignment: Alignment | None = None
    occupancy: OccupancyMetrics | None = None
    ate: AteResult | None = None
    rpe: RelativeError | None = None
    relations: RelativeError | None = None
    loop_closure: LoopClosureResult | None = None
    extra: dict = field(default_factory=dict)
    coverage: Coverage | None = None

    def to_json(self, relative_to: Path | None = None) -> dict:
        """Plain-type dict; ``map_yaml`` relative to ``relative_to`` when given."""
        map_yaml = self.map_yaml
        if map_yaml is not None and relative_to is not None:
            map_yaml = os.path.relpath(Path(map_yaml).resolve(), Path(relative_to).resolve())
        return {
            "name": self.name,
            "seed": self.seed,
            "map_yaml": map_yaml,
            "mapscore": self.mapscore.to_json(),
            "coverage": _opt_to_json(self.coverage),
            "alignment": _opt_to_json(self.alignment),
            "occupancy": _opt_to_json(self.occupancy),
            "ate": _opt_to_json(self.ate),
            "rpe": _opt_to_json(self.rpe),
            "relations": _opt_to_json(self.relations),
            "loop_closure": _opt_to_json(self.loop_closure),
            "extra": dict(self.extra),
        }

    @classmethod
    def from_json(cls, d: dict, base_dir: Path | None = None) -> TrialResult:
        """Inverse of ``to_json``; a relative ``map_yaml`` is resolved against ``base_dir``."""
        map_yaml = d.get("map_yaml")
        if map_yaml is not None and base_dir is not None and not os.path.isabs(map_yaml):
            map_yaml = str(Path(base_dir) / map_yaml)

        def opt(key, kind):
            return None if d.get(key) is None else kind.from_json(d[key])

        return cls(
            name=str(d["name"]),
            mapscore=MapScore.from_json(d["mapscore"]),
            seed=d.get("seed"),
            map_yaml=map_yaml,
            alignment=opt("alignment", Alignment),
            occupancy=opt("occupancy", OccupancyMetrics),
            ate=opt("ate", AteResult),
            rpe=opt("rpe", RelativeError),
            relations=opt("relations", RelativeError),
            loop_closure=opt("loop_closure", LoopClosureResult),
            extra=dict(d.get("extra", {})),
            coverage=opt("coverage", Coverage),
        )


@dataclass(frozen=True)
class ConditionResult:
    """The trials ``(K,)`` of one condition (e.g. ``with_corrector``) and their statistics."""

    name: str
    trials: tuple[TrialResult, ...]

    def mapscore_stats(self) -> dict:
        """``{"overall"|"free"|"occupied": {"mean", "std", "n"}}`` over trials."""
        return {k: _stats(getattr(t.mapscore, k) for t in self.trials) for k in MAPSCORE_KEYS}

    def coverage_stats(self) -> dict:
        """``{"overall"|"free"|"occupied": {"mean", "std", "n"}}`` of coverage over trials."""
        cov = [t.coverage for t in self.trials if t.coverage is not None]
        return {k: _stats(getattr(c, k) for c in cov) for k in MAPSCORE_KEYS}

    def loop_closures(self) -> dict:
        """``{"closed": k, "total": K', "not_applicable": n}`` over trials with a criterion."""
        lc = [t.loop_closure for t in self.trials if t.loop_closure is not None]
        applicable = [r for r in lc if r.applicable]
        return {
            "closed": sum(1 for r in applicable if r.closed),
            "total": len(applicable),
            "not_applicable": len(lc) - len(applicable),
        }

    def ate_stats(self) -> dict:
        """ATE RMSE (m) ``{"mean", "std", "n"}`` over trials with an ATE."""
        return _stats(t.ate.rmse for t in self.trials if t.ate is not None)

    def f1_stats(self) -> dict:
        """Occupied-cell F1 ``{"mean", "std", "n"}`` over trials."""
        return _stats(t.occupancy.f1 for t in self.trials if t.occupancy is not None)

    def ranked(self) -> list[TrialResult]:
        """Trials by overall MapScore, best first (NaN last; ties keep trial order)."""

        def key(t: TrialResult) -> float:
            v = t.mapscore.overall
            return math.inf if math.isnan(v) else -v

        return sorted(self.trials, key=key)

    def to_json(self, relative_to: Path | None = None) -> dict:
        """Plain-type dict: statistics and per-trial values (module doc)."""
        return {
            "n_trials": len(self.trials),
            "mapscore": self.mapscore_stats(),
            "coverage": self.coverage_stats(),
            "loop_closures": self.loop_closures(),
            "ate_rmse": self.ate_stats(),
            "occupied_f1": self.f1_stats(),
            "trials": [t.to_json(relative_to) for t in self.trials],
        }

    @classmethod
    def from_json(cls, name: str, d: dict, base_dir: Path | None = None) -> ConditionResult:
        """Inverse of ``to_json`` (the statistics are recomputed from the trials)."""
        return cls(name, tuple(TrialResult.from_json(t, base_dir) for t in d["trials"]))


def report_conventions(config: EvalConfig) -> dict:
    """Every convention behind the report's numbers, as plain text (the report prints them)."""
    c = {f"mapscore.{k}": v for k, v in mapscore_conventions(config.map_score).items()}
    lc, tr = config.loop_closure, config.trajectory
    c.update(
        {
            "maps_from_disk": "map numbers are computed from the saved map_server maps (PGM+YAML)",
            "coverage": (
                "fraction of the truth's known (free / occupied) cells that the estimate knows "
                "(map_server reads it free or occupied), on the truth grid through the same "
                "alignment as MapScore; per truth class as for MapScore"
            ),
            "alignment": (
                "estimate map (SLAM frame = first pose) -> truth frame: exact from the known "
                "initial pose when given (method initial_pose), else automatic coarse-to-fine "
                "search over yaw and translation maximising occupied-cell agreement (method "
                "automatic); score = fraction of estimate occupied cells within 1 cell of a truth "
                "occupied cell"
            ),
            "occupancy": (
                f"occupied-cell precision/recall/F1 on the truth grid, tolerance "
                f"{config.occupancy.tolerance_cells} cell(s) (Chebyshev)"
            ),
            "ate": (
                f"translational ATE (m) after {tr.align} alignment (no scale), poses matched by "
                f"timestamp within {tr.max_dt} s"
                + (
                    ", reference propagated with odometry between its poses"
                    if tr.interpolate_reference
                    else ""
                )
            ),
            "rpe": (
                f"relative pose error over {tr.rpe_delta} {tr.rpe_unit}, translational m, "
                "rotational deg"
            ),
            "relations": (
                "Kümmerle et al. (2009) relation error, translational m and rotational deg, "
                "mean ± std"
            ),
            "loop_closure": (
                f"revisit: truth pose within {lc.revisit_radius} m of one >= {lc.min_travel} m "
                "of travel earlier (one pair per revisit event, the closest); closed when every "
                f"pair's estimated relative pose is within {lc.max_trans_err} m and "
                f"{lc.max_rot_err_deg} deg of the truth; k/K counts closed / trials with a revisit"
            ),
            "statistics": "mean ± sample std (ddof 1) over trials; n/a for one trial; NaN skipped",
        }
    )
    return c


@dataclass(frozen=True)
class Report:
    """All conditions of one evaluation, with the config and conventions that produced it."""

    conditions: dict[str, ConditionResult]
    config: dict = field(default_factory=dict)
    conventions: dict = field(default_factory=dict)
    truth_map: str | None = None
    metadata: dict = field(default_factory=dict)
    ground_truth: dict = field(default_factory=dict)

    def ordered_names(self) -> list[str]:
        """Condition names: ``without_corrector``, ``with_corrector`` first, then the others."""
        known = [n for n in CONDITION_ORDER if n in self.conditions]
        return known + [n for n in self.conditions if n not in CONDITION_ORDER]

    def to_json(self, relative_to: Path | None = None) -> dict:
        """Plain-type dict (module doc); paths relative to ``relative_to`` when given."""
        truth = self.truth_map
        if truth is not None and relative_to is not None:
            truth = os.path.relpath(Path(truth).resolve(), Path(relative_to).resolve())
        return {
            "schema": SCHEMA,
            "truth_map": truth,
            "config": self.config,
            "conventions": self.conventions,
            "metadata": self.metadata,
            "ground_truth": self.ground_truth_info(),
            "conditions": {
                n: self.conditions[n].to_json(relative_to) for n in self.ordered_names()
            },
        }

    @classmethod
    def from_json(cls, d: dict, base_dir: Path | None = None) -> Report:
        """Inverse of ``to_json``; relative paths resolved against ``base_dir``."""
        if d.get("schema") != SCHEMA:
            raise LogFormatError(
                f"report.json: schema must be {SCHEMA!r}, found {d.get('schema')!r}"
            )
        truth = d.get("truth_map")
        if truth is not None and base_dir is not None and not os.path.isabs(truth):
            truth = str(Path(base_dir) / truth)
        return cls(
            conditions={
                n: ConditionResult.from_json(n, c, base_dir) for n, c in d["conditions"].items()
            },
            config=dict(d.get("config", {})),
            conventions=dict(d.get("conventions", {})),
            truth_map=truth,
            metadata=dict(d.get("metadata", {})),
            ground_truth=dict(d.get("ground_truth") or {}),
        )

    @classmethod
    def read(cls, path) -> Report:
        """Read ``report.json`` (a file or the folder holding it)."""
        path = Path(path)
        if path.is_dir():
            path = path / "report.json"
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as err:  # ValueError: bad JSON or not UTF-8
            raise LogFormatError(f"{path}: cannot read the report ({err})") from None
        try:
            return cls.from_json(d, path.parent)
        except SlamAnnError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
            # Valid JSON of the wrong shape: name the file, not a bare KeyError.
            raise LogFormatError(
                f"{path}: not a slam-ann report ({type(err).__name__}: {err})"
            ) from None

    def ground_truth_info(self) -> dict:
        """The ground truth's description with its ``mode`` always present (``"not recorded"``
        for a report made without one)."""
        return {"mode": GT_NOT_RECORDED, **self.ground_truth}

    def eval_config(self) -> EvalConfig:
        """The ``EvalConfig`` stored in the report (defaults if none was stored)."""
        return EvalConfig.from_dict(self.config) if self.config else EvalConfig()

    # -----------------------------------------------------------------------------------------
    def render_markdown(
        self, figures: dict[str, str] | None = None, relative_to: Path | None = None
    ) -> str:
        """report.md: summary table, per-trial tables, figures and the conventions section.

        ``figures``: ``{caption: path relative to the report}``; map paths are printed relative to
        ``relative_to`` when given (as in report.json).
        """
        cfg = self.eval_config()

        def shown(path: str | None) -> str | None:
            if path is None or relative_to is None:
                return path
            return os.path.relpath(Path(path).resolve(), Path(relative_to).resolve())

        dec = cfg.report.decimals
        out = ["# SLAM evaluation report", ""]
        if self.truth_map:
            out += [f"Ground-truth map: `{shown(self.truth_map)}`", ""]
        gt = self.ground_truth_info()
        cells = gt.get("cells") or {}
        line = f"Ground-truth mode: `{gt['mode']}`"
        if cells:
            line += (
                f" ({cells.get('known', 0)} known cells: {cells.get('free', 0)} free, "
                f"{cells.get('occupied', 0)} occupied)"
            )
        out += [line, ""]
        for k, v in self.metadata.items():
            out.append(f"- {k}: {v}")
        if self.metadata:
            out.append("")
        out += [
            "## Summary",
            "",
            "| condition | trials | MapScore overall | MapScore free | MapScore occupied "
            "| coverage overall | coverage free | coverage occupied "
            "| loop closures | ATE RMSE (m) | occupied F1 |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name in self.ordered_names():
            c = self.conditions[name]
            ms = c.mapscore_stats()
            lc = c.loop_closures()
            cov = c.coverage_stats()
            cells = [name, str(len(c.trials)), *(_pm(ms[k], dec) for k in MAPSCORE_KEYS)]
            cells += [_pm(cov[k], dec) for k in MAPSCORE_KEYS]
            cells += [
                f"{lc['closed']}/{lc['total']}" if lc["total"] else "n/a",
                _pm(c.ate_stats(), dec),
                _pm(c.f1_stats(), dec),
            ]
            out.append("| " + " | ".join(cells) + " |")
        out += ["", "## Per-trial scores", ""]
        for name in self.ordered_names():
            out += [
                f"### {name}",
                "",
                "| trial | seed | overall | free | occupied | coverage | coverage free "
                "| coverage occupied | F1 | ATE RMSE (m) | loop closed "
                "| align x (m) | align y (m) | align yaw (deg) | align method | align score "
                "| map |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for t in self.conditions[name].trials:
                a = t.alignment
                lc = t.loop_closure
                loop = (
                    "n/a"
                    if lc is None or not lc.applicable
                    else (f"{'yes' if lc.closed else 'no'} ({lc.n_closed_pairs}/{lc.n_pairs})")
                )
                cells = [
                    t.name,
                    "" if t.seed is None else str(t.seed),
                    *(_fmt(getattr(t.mapscore, k), dec) for k in MAPSCORE_KEYS),
                    *(
                        _fmt(None if t.coverage is None else getattr(t.coverage, k), dec)
                        for k in MAPSCORE_KEYS
                    ),
                    _fmt(None if t.occupancy is None else t.occupancy.f1, dec),
                    _fmt(None if t.ate is None else t.ate.rmse, dec),
                    loop,
                    _fmt(None if a is None else a.pose[0], dec),
                    _fmt(None if a is None else a.pose[1], dec),
                    _fmt(None if a is None else a.yaw_deg, dec),
                    "n/a" if a is None else a.method,
                    _fmt(None if a is None else a.score, dec),
                    "" if t.map_yaml is None else f"`{shown(t.map_yaml)}`",
                ]
                out.append("| " + " | ".join(cells) + " |")
            out.append("")
        if figures:
            out += ["## Figures", ""]
            for caption, rel in figures.items():
                out += [f"### {caption}", "", f"![{caption}]({rel})", ""]
        out += ["## Conventions", ""]
        for k, v in self.conventions.items():
            out.append(f"- **{k}**: {v}")
        out.append("")
        return "\n".join(out)

    def write(
        self,
        out_dir,
        truth: OccupancyMap | None = None,
        load_map: MapLoader | None = None,
    ) -> dict[str, Path]:
        """Write report.json, figures (if enabled) and report.md into ``out_dir``, atomically.

        Figures need the truth map (``truth`` or the stored ``truth_map``) and the saved estimate
        maps (read with ``load_map``, map_server's reader by default). Returns the written paths.
        """
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        cfg = self.eval_config()
        paths: dict[str, Path] = {}
        paths["json"] = write_text_atomic(
            out_dir / "report.json",
            json.dumps(_clean(self.to_json(out_dir)), indent=2, allow_nan=False) + "\n",
        )
        figures: dict[str, str] = {}
        if cfg.report.figures:
            load_map = load_map or default_load_map
            if truth is None and self.truth_map is not None:
                truth = load_map(Path(self.truth_map))
            if truth is not None:
                for caption, p in write_figures(self, out_dir / "figures", truth, load_map).items():
                    figures[caption] = os.path.relpath(p, out_dir)
                    paths[caption] = p
        paths["md"] = write_text_atomic(
            out_dir / "report.md", self.render_markdown(figures, relative_to=out_dir)
        )
        return paths


def _fmt(v, decimals: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{decimals}f}"


def _pm(stats: dict, decimals: int) -> str:
    if stats["mean"] is None:
        return "n/a"
    return f"{_fmt(stats['mean'], decimals)} ± {_fmt(stats['std'], decimals)}"


# ---------------------------------------------------------------------------------------------
# Evaluating one trial


def evaluate_trial(
    name: str,
    map_yaml,
    truth: OccupancyMap,
    config: EvalConfig | None = None,
    *,
    seed: int | None = None,
    initial_pose=None,
    estimate_to_truth=None,
    estimate: Trajectory | None = None,
    reference: Trajectory | None = None,
    odometry: Trajectory | None = None,
    relations: Relations | None = None,
    extra: dict | None = None,
    load_map: MapLoader | None = None,
) -> TrialResult:
    """Score one trial from its *saved* map ``map_yaml`` against ``truth (H, W)``.

    Alignment: ``estimate_to_truth`` ``(x, y, yaw)`` if given (method ``given``), else the exact
    one from ``initial_pose`` (the robot's first pose in the truth frame), else ``align_maps``.
    ``estimate`` / ``reference`` trajectories (reference: ground-truth or reference poses) give ATE,
    RPE and the loop-closure criterion; ``relations`` give the Kümmerle relation error.
    """
    config = config or EvalConfig()
    load_map = load_map or default_load_map
    est_map = load_map(Path(map_yaml))
    msc = config.map_score
    if estimate_to_truth is not None:
        pose = tuple(float(v) for v in estimate_to_truth)
        alignment = Alignment(pose, score_alignment(est_map, truth, pose, msc), "given")
    elif initial_pose is not None:
        alignment = alignment_from_initial_pose(est_map, truth, initial_pose, msc)
    else:
        alignment = align_maps(est_map, truth, config.align, msc)
    score = map_score(est_map, truth, msc, alignment.pose)
    cov = coverage(est_map, truth, msc, alignment.pose)
    occ = occupancy_metrics(est_map, truth, config.occupancy, msc, alignment.pose)
    ate_res = rpe_res = lc_res = rel_res = None
    tr = config.trajectory
    if estimate is not None and reference is not None:
        ate_res = ate(
            estimate,
            reference,
            tr.max_dt,
            tr.align,
            tr.interpolate_reference,
            odometry,
            tr.propagate_from,
        )
        rpe_res = rpe(
            estimate,
            reference,
            tr.rpe_delta,
            tr.rpe_unit,
            tr.max_dt,
            tr.interpolate_reference,
            odometry,
            tr.propagate_from,
        )
        lc_res = loop_closure(estimate, reference, config.loop_closure)
    if estimate is not None and relations is not None:
        rel_res = relations_error(estimate, relations, tr.max_dt)
    return TrialResult(
        name=name,
        mapscore=score,
        seed=seed,
        map_yaml=str(map_yaml),
        alignment=alignment,
        occupancy=occ,
        ate=ate_res,
        rpe=rpe_res,
        relations=rel_res,
        loop_closure=lc_res,
        extra=dict(extra or {}),
        coverage=cov,
    )


def make_report(
    conditions: dict[str, list[TrialResult]],
    config: EvalConfig | None = None,
    truth_map=None,
    metadata: dict | None = None,
    ground_truth: dict | None = None,
) -> Report:
    """A ``Report`` from trial results per condition, with the config and its conventions.

    ``ground_truth``: what the maps were scored against, at least ``{"mode": ...}`` (e.g. also
    ``source`` and ``cells``: ``{"known", "free", "occupied"}`` counts); report.md and report.json
    print it."""
    config = config or EvalConfig()
    return Report(
        conditions={n: ConditionResult(n, tuple(ts)) for n, ts in conditions.items()},
        config=config.to_dict(),
        conventions=report_conventions(config),
        truth_map=None if truth_map is None else str(truth_map),
        metadata=dict(metadata or {}),
        ground_truth=dict(ground_truth or {}),
    )


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib Agg, no pyplot state)


def _figure(ncols: int, nrows: int = 1, size=(4.0, 3.6)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path, dpi: int) -> Path:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return path


def _map_image(values: np.ndarray) -> np.ndarray:
    # map_server colours: free white, occupied black, unknown grey (m values in [0, 1]).
    return 1.0 - np.where(np.isnan(values), 0.5, values)


def write_figures(
    report: Report, fig_dir, truth: OccupancyMap, load_map: MapLoader | None = None
) -> dict[str, Path]:
    """Figures: per condition GT | best | worst maps and their difference images, plus the
    per-trial score plot. Maps are read from disk and drawn on the truth grid through each
    trial's stored alignment. Returns ``{caption: path}``."""
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    load_map = load_map or default_load_map
    cfg = report.eval_config()
    msc = cfg.map_score
    dpi = cfg.report.dpi
    fig_dir = Path(fig_dir)
    n = truth_values(truth, msc)
    extent = truth.grid.extent
    out: dict[str, Path] = {}
    for name in report.ordered_names():
        ranked = [t for t in report.conditions[name].ranked() if t.map_yaml is not None]
        if not ranked:
            continue
        picks = [("best", ranked[0]), ("worst", ranked[-1])]
        fig = _figure(3)
        ax = fig.add_subplot(1, 3, 1)
        ax.imshow(_map_image(n), cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent)
        ax.set_title("ground truth")
        diffs = []
        for k, (label, t) in enumerate(picks):
            est = load_map(Path(t.map_yaml))
            pose = t.alignment.pose if t.alignment is not None else (0.0, 0.0, 0.0)
            m = estimate_values(resample_to_grid(est, truth.grid, pose), msc)
            diffs.append((label, t, np.where(np.isnan(n), np.nan, m - n)))
            ax = fig.add_subplot(1, 3, k + 2)
            ax.imshow(_map_image(m), cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent)
            ax.set_title(f"{label}: {t.name} (MapScore {t.mapscore.overall:.4f})")
        for ax in fig.axes:
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        fig.suptitle(f"{name}: ground truth, best and worst map")
        out[f"{name}: maps"] = _save(fig, fig_dir / f"maps_{name}.png", dpi)

        fig = _figure(2)
        cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.85")
        for k, (label, t, d) in enumerate(diffs):
            ax = fig.add_subplot(1, 2, k + 1)
            im = ax.imshow(d, cmap=cmap, vmin=-1, vmax=1, origin="lower", extent=extent)
            ax.set_title(f"{label}: m - n ({t.name})")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        fig.colorbar(im, ax=fig.axes, shrink=0.8, label="m - n (grey: truth unknown)")
        out[f"{name}: difference"] = _save(fig, fig_dir / f"difference_{name}.png", dpi)

    fig = _figure(3, size=(4.0, 3.2))
    for k, key in enumerate(MAPSCORE_KEYS):
        ax = fig.add_subplot(1, 3, k + 1)
        for name in report.ordered_names():
            vals = [getattr(t.mapscore, key) for t in report.conditions[name].trials]
            ax.plot(np.arange(len(vals)), vals, "o", label=name)
        ax.set_title(f"MapScore {key}")
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    fig.axes[0].legend(fontsize="small")
    out["per-trial MapScore"] = _save(fig, fig_dir / "scores.png", dpi)
    return out


def write_tensorboard(report: Report, log_dir) -> Path:
    """Log per-trial scores as TensorBoard scalars (``<condition>/<metric>``, step = trial index)
    and report.md as text. Needs the ``tensorboard`` package (a slam-ann dependency)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as err:  # pragma: no cover - tensorboard is a declared dependency
        from slam_ann.errors import MissingDependencyError

        raise MissingDependencyError(
            f"TensorBoard logging needs `pip install tensorboard` ({err})"
        ) from None
    writer = SummaryWriter(log_dir=str(log_dir))
    try:
        for name in report.ordered_names():
            for k, t in enumerate(report.conditions[name].trials):
                for key in MAPSCORE_KEYS:
                    v = getattr(t.mapscore, key)
                    if not math.isnan(v):
                        writer.add_scalar(f"{name}/mapscore_{key}", v, k)
                if t.ate is not None:
                    writer.add_scalar(f"{name}/ate_rmse", t.ate.rmse, k)
                if t.occupancy is not None and not math.isnan(t.occupancy.f1):
                    writer.add_scalar(f"{name}/occupied_f1", t.occupancy.f1, k)
        writer.add_text("report", report.render_markdown())
    finally:
        writer.close()
    return Path(log_dir)


# ---------------------------------------------------------------------------------------------
# Verification: report.md == report.json == recomputation from the saved maps


_ROW = re.compile(r"^\|(.*)\|\s*$")


def parse_trial_tables(markdown: str) -> dict[str, dict[str, dict[str, str]]]:
    """``{condition: {trial: {column: cell}}}`` from report.md's per-trial tables."""
    out: dict[str, dict[str, dict[str, str]]] = {}
    section = condition = None
    header: list[str] | None = None
    for line in markdown.splitlines():
        if line.startswith("## "):
            section, condition, header = line[3:].strip(), None, None
            continue
        if section != "Per-trial scores":
            continue
        if line.startswith("### "):
            condition, header = line[4:].strip(), None
            out[condition] = {}
            continue
        m = _ROW.match(line)
        if condition is None or m is None:
            continue
        cells = [c.strip() for c in m.group(1).split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("-:"):
            out[condition][cells[0]] = dict(zip(header, cells, strict=False))
    return out


def parse_summary_table(markdown: str) -> dict[str, dict[str, str]]:
    """``{condition: {column: cell}}`` from report.md's summary table."""
    out: dict[str, dict[str, str]] = {}
    section = None
    header: list[str] | None = None
    for line in markdown.splitlines():
        if line.startswith("## "):
            section, header = line[3:].strip(), None
            continue
        m = _ROW.match(line)
        if section != "Summary" or m is None:
            continue
        cells = [c.strip() for c in m.group(1).split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("-:"):
            out[cells[0]] = dict(zip(header, cells, strict=False))
    return out


def verify_report(
    report_dir, truth: OccupancyMap | None = None, load_map: MapLoader | None = None
) -> list[str]:
    """Check a written report: each trial's MapScore and coverage recomputed from its saved map
    (with the stored alignment and config) equal report.json, and report.md prints report.json's
    values.

    Returns the mismatches as readable lines (empty when the report is consistent).
    """
    report_dir = Path(report_dir)
    report = Report.read(report_dir)
    raw = json.loads((report_dir / "report.json").read_text())
    load_map = load_map or default_load_map
    cfg = report.eval_config()
    dec = cfg.report.decimals
    problems: list[str] = []
    if truth is None:
        if report.truth_map is None:
            raise DataError(f"{report_dir}/report.json: no truth_map stored and none given")
        truth = load_map(Path(report.truth_map))
    md_path = report_dir / "report.md"
    markdown = md_path.read_text() if md_path.exists() else ""
    tables = parse_trial_tables(markdown)
    summary = parse_summary_table(markdown)
    if not md_path.exists():
        problems.append(f"{md_path}: missing")
    for name in report.ordered_names():
        stats = report.conditions[name].mapscore_stats()
        row = summary.get(name)
        if md_path.exists() and row is None:
            problems.append(f"{name}: no summary row in report.md")
            continue
        for key in MAPSCORE_KEYS:
            stored = raw["conditions"][name]["mapscore"][key]
            for part in ("mean", "std"):
                a, b = stored.get(part), stats[key][part]
                if (a is None) != (b is None) or (a is not None and abs(a - b) > VERIFY_ATOL):
                    problems.append(
                        f"{name}: mapscore.{key}.{part} {a!r} in report.json, {b!r} from its trials"
                    )
            want = _pm(stats[key], dec)
            if row is not None and row.get(f"MapScore {key}") != want:
                problems.append(
                    f"{name}: summary MapScore {key} {row.get(f'MapScore {key}')!r} in report.md, "
                    f"{want!r} from report.json"
                )
    for name in report.ordered_names():
        for t in report.conditions[name].trials:
            where = f"{name}/{t.name}"
            if t.map_yaml is None:
                problems.append(f"{where}: no saved map recorded")
                continue
            est = load_map(Path(t.map_yaml))
            pose = t.alignment.pose if t.alignment is not None else (0.0, 0.0, 0.0)
            again = map_score(est, truth, cfg.map_score, pose)
            row = tables.get(name, {}).get(t.name)
            if md_path.exists() and row is None:
                problems.append(f"{where}: no row in report.md")
            for key in MAPSCORE_KEYS:
                stored, redo = getattr(t.mapscore, key), getattr(again, key)
                same = (math.isnan(stored) and math.isnan(redo)) or abs(
                    stored - redo
                ) <= VERIFY_ATOL
                if not same:
                    problems.append(
                        f"{where}: mapscore.{key} {stored!r} in report.json, {redo!r} from the map"
                    )
                if row is not None and row.get(key) != _fmt(stored, dec):
                    problems.append(
                        f"{where}: mapscore.{key} {row.get(key)!r} in report.md, "
                        f"{_fmt(stored, dec)!r} in report.json"
                    )
            if t.coverage is None:
                problems.append(f"{where}: no coverage in report.json")
                continue
            cov = coverage(est, truth, cfg.map_score, pose)
            if cov != t.coverage:
                problems.append(
                    f"{where}: coverage {t.coverage.to_json()} in report.json, {cov.to_json()} "
                    "from the map"
                )
            if row is not None and row.get("coverage") != _fmt(t.coverage.overall, dec):
                problems.append(
                    f"{where}: coverage {row.get('coverage')!r} in report.md, "
                    f"{_fmt(t.coverage.overall, dec)!r} in report.json"
                )
    return problems
