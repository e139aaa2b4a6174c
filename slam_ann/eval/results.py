"""Typed trial/condition/report results and their JSON form, report.json.

Every map number of a trial is computed from the map *read back from disk* (the map_server PGM +
YAML that SLAM saved, through ``slam_ann.io.map_server.read_map``), never from in-memory
probabilities, so ``slam_ann.eval.verify.verify_report`` can recompute each MapScore from the
saved maps and the stored alignment and compare it with report.json and report.md (rendered by
``slam_ann.eval.markdown``; figures: ``slam_ann.eval.figures``; the folder written by
``slam_ann.eval.report.write_report``; scoring a trial: ``slam_ann.eval.trial``).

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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slam_ann.errors import LogFormatError, SlamAnnError
from slam_ann.eval.align import Alignment
from slam_ann.eval.config import EvalConfig
from slam_ann.eval.coverage import Coverage
from slam_ann.eval.loop_closure import LoopClosureResult
from slam_ann.eval.map_score import MapScore
from slam_ann.eval.map_score import conventions as mapscore_conventions
from slam_ann.eval.occupancy_metrics import OccupancyMetrics
from slam_ann.eval.trajectory_metrics import AteResult, RelativeError
from slam_ann.grid.spec import OccupancyMap

SCHEMA = "slam_ann.eval.report/1"
GT_NOT_RECORDED = "not recorded"
CONDITION_ORDER = ("without_corrector", "with_corrector")
MAPSCORE_KEYS = ("overall", "free", "occupied")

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
