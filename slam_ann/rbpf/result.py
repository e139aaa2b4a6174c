"""What a SLAM run returns and writes: per-trial best maps and paths, and a per-scan log."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.jsonio import plain
from slam_ann.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class ScanRecord:
    """One processed scan: ``frame`` (index in the log), ``stamp`` (s), and per trial ``(K,)``:
    ``neff`` (before any resampling), ``resampled``, ``best_weight`` (largest normalised weight),
    ``match_score`` (mean hill-climb score over particles), ``accepted`` (fraction of particles
    whose match beat ``minimum_score``); ``rounds``: batched hill-climb rounds."""

    frame: int
    stamp: float
    neff: np.ndarray
    resampled: np.ndarray
    best_weight: np.ndarray
    match_score: np.ndarray
    accepted: np.ndarray
    rounds: int


def gmapping_trinary(occ: OccupancyMap, occ_thresh: float) -> OccupancyMap:
    """slam_gmapping's published map: occupied where ``p > occ_thresh``, free where known and not
    occupied, unknown (NaN) where never visited. Values 1 / 0 / NaN."""
    p = occ.occupancy
    out = np.where(np.isnan(p), np.nan, (p > occ_thresh).astype(np.float32))
    return OccupancyMap(out.astype(np.float32), occ.grid)


@dataclass(eq=False)
class SlamResult:
    """A finished run. Per trial ``k``: ``trajectories[k]`` the best particle's poses at every
    processed scan, ``maps[k]`` its occupancy probability (NaN unknown; a list, or
    ``slam_ann.grid.packed.PackedMaps`` that unpacks on access), ``best_particles[k]`` its
    index; ``records`` the per-scan log; ``timings`` seconds per stage; ``readings`` and
    ``processed`` counts; ``wall_time`` seconds for ``run``; ``memory`` the map store's
    accounting (``slam_ann.grid.pool.TileMaps.stats``: tiles in the pool, shared, peak
    bytes); ``input_meta`` how the log was read
    (``ScanLog.meta``, written to ``slam.json`` under ``input``)."""

    grid: GridSpec
    trajectories: list[Trajectory]
    maps: Sequence[OccupancyMap]
    best_particles: np.ndarray
    records: list[ScanRecord]
    timings: dict[str, float]
    readings: int
    processed: int
    wall_time: float
    occ_thresh: float
    seeds: list[int] = field(default_factory=list)
    memory: dict = field(default_factory=dict)
    # How the input log was read (``ScanLog.meta``: format, time offset, ...); None: unknown.
    input_meta: dict | None = None

    @property
    def trials(self) -> int:
        """K."""
        return len(self.maps)

    def trinary_map(self, trial: int) -> OccupancyMap:
        """Trial ``trial``'s best map as slam_gmapping publishes it (see ``gmapping_trinary``)."""
        return gmapping_trinary(self.maps[trial], self.occ_thresh)

    def scan_log_csv(self, trial: int) -> str:
        """The per-scan log of one trial as CSV text."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(
            [
                "frame",
                "stamp",
                "neff",
                "resampled",
                "best_weight",
                "match_score",
                "accepted",
                "rounds",
            ]
        )
        for r in self.records:
            w.writerow(
                [
                    r.frame,
                    f"{r.stamp:.6f}",
                    f"{r.neff[trial]:.4f}",
                    int(r.resampled[trial]),
                    f"{r.best_weight[trial]:.6f}",
                    f"{r.match_score[trial]:.4f}",
                    f"{r.accepted[trial]:.3f}",
                    r.rounds,
                ]
            )
        return buf.getvalue()

    def summary(self) -> dict:
        """Plain-type run summary (JSON friendly)."""
        per_scan = self.processed or 1
        return {
            "readings": self.readings,
            "processed": self.processed,
            "trials": self.trials,
            "seeds": self.seeds,
            "wall_time_s": self.wall_time,
            "timings_s": self.timings,
            "ms_per_processed_scan": {k: 1000 * v / per_scan for k, v in self.timings.items()},
            "resamplings": [
                int(sum(bool(r.resampled[k]) for r in self.records)) for k in range(self.trials)
            ],
            "grid": self.grid.to_dict(),
            "memory": self.memory,
            **({"input": plain(self.input_meta)} if self.input_meta is not None else {}),
        }

    def save(self, out_dir: str | Path, preview: bool = True) -> list[Path]:
        """Write, for trial 0 in ``out_dir`` and for every trial in ``out_dir/trial_<k>/`` when
        K > 1: ``map.pgm`` + ``map.yaml`` (map_server trinary), ``trajectory.tum``, ``scans.csv``,
        and ``map.png`` (with ``preview``); plus ``slam.json`` (the run summary). Atomic writes."""
        from slam_ann.rbpf.output import save_trials

        return save_trials(self, out_dir, preview).written
