"""The batched RBPF: GMapping's per-reading loop, with every particle of every trial as one tensor.

Per reading (Grisetti, Stachniss, Burgard 2007; docs/slam.md): sample motion for all
particles; if the robot moved ``linear_update`` / ``angular_update`` (or ``temporal_update`` s
passed) since the last processed scan, process it: (1) scan-match every particle against its own
map (the improved proposal), (2) add the log-likelihood at the chosen pose to its weight (eq. 6),
(3) resample the trials whose Neff fell below ``resample_threshold * N`` (eq. 7), (4) integrate
the scan into every particle's map (eq. 8). The first reading is only integrated.

Trials are independent filters run side by side: trial ``k`` draws from its own generator seeded
``seed + k``, so a batch of K trials gives the same results as K runs with those seeds.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np
import torch

from slam_ann.device import resolve_device
from slam_ann.errors import ConfigError, LogFormatError, ShapeError, SlamAnnError
from slam_ann.geometry import relative
from slam_ann.grid.cells import TILE, field_table, occupancy
from slam_ann.grid.frame import grid_transform, to_cells
from slam_ann.grid.pool import TileMaps, tile_box_count
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.heap import TENSOR, tune_heap
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.rbpf import gate
from slam_ann.rbpf.config import GMappingConfig, MatchTarget, OnOutside
from slam_ann.rbpf.extent import BORDER_CELLS, extent_around, extent_from_log
from slam_ann.rbpf.history import History
from slam_ann.rbpf.kernels import make_kernels
from slam_ann.rbpf.motion import increment_and_std, prior_sigma
from slam_ann.rbpf.resample import (
    effective_sample_size,
    keep_survivors_in_place,
    normalized_log_weights,
    systematic_resample,
)
from slam_ann.rbpf.result import ScanRecord, SlamResult
from slam_ann.rbpf.rng import CounterRNG
from slam_ann.rbpf.scan import prepare_scan
from slam_ann.rbpf.state import FilterState
from slam_ann.threads import intra_op_threads
from slam_ann.trajectory import Trajectory

STAGES = ("motion", "prepare", "scan_match", "likelihood", "resample", "map_update")


class RBPF:
    """A batch of K GMapping-style filters of N particles each.

    ``RBPF(config, laser, angles, trials=K, seed=s).run(log) -> SlamResult`` offline, or
    ``step(ranges, odom, stamp)`` per reading online. ``angles (B,)``: beam directions in the
    laser frame; ``laser``: band, timing and mount (``slam_ann.io.log.LaserInfo``);
    ``backend``: ``auto`` (native C kernels on CPU when a compiler is present, tensor programs
    otherwise and on CUDA), ``native``, ``torch`` (eager tensor programs) or ``compile`` (the tensor
    programs fused by ``torch.compile``).
    """

    def __init__(
        self,
        config: GMappingConfig,
        laser: LaserInfo,
        angles: np.ndarray,
        trials: int = 1,
        seed: int = 0,
        device: str | torch.device = "cpu",
        grid: GridSpec | None = None,
        backend: str = "auto",
    ):
        if trials < 1:
            raise ConfigError(f"trials must be >= 1, got {trials}")
        self.cfg = config
        self.laser = laser
        self.angles = np.asarray(angles, dtype=np.float64)
        self.trials = int(trials)
        self.seed = int(seed)
        self.device = torch.device(resolve_device(device))
        self.grid = grid
        self.table = field_table(config.kernel_size, config.delta, config.sigma, config.lsigma)
        self.kernels, self.backend = make_kernels(backend, config, self.table, self.device)
        tensor_cpu = self.backend != "native" and self.device.type == "cpu"
        if tensor_cpu:
            tune_heap(TENSOR)  # eager operations allocate 1-7 MiB results (slam_ann.heap)
        # Each reading's work runs at this many torch threads (slam_ann.threads); the C kernels
        # take their OpenMP threads from torch's count, so they keep the caller's.
        self._threads = config.tensor_threads if tensor_cpu else 0
        # One counter-based stream per trial (seed + k): all trials draw in one tensor program,
        # and a batch gives exactly what K separate runs give (slam_ann.rbpf.rng).
        self.rng = CounterRNG([self.seed + k for k in range(trials)], self.device)
        self.state: FilterState | None = None
        self.history = History()
        self.records: list[ScanRecord] = []
        self.timings: dict[str, float] = defaultdict(float)
        self.readings = 0
        self._last_odom: np.ndarray | None = None
        self._last_stamp: float | None = None
        self._last_processed_stamp = -math.inf
        self._linear = 0.0
        self._angular = 0.0
        self._count = 0
        self._finished = False  # run() ended: only the best particles' maps are left

    # ------------------------------------------------------------------ timing
    @contextmanager
    def _timed(self, stage: str):
        # CUDA kernels run asynchronously: without a synchronisation on both sides a stage's
        # time would land on whichever later stage first waits for the device.
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        t0 = time.perf_counter()
        yield
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        self.timings[stage] += time.perf_counter() - t0

    # ------------------------------------------------------------------ setup
    def _init_state(self, pose: np.ndarray, reach: float) -> None:
        K, N = self.trials, self.cfg.particles
        grid = self.grid or extent_around(pose, reach, self.cfg)
        dev = self.device
        # As GMapping: every particle starts at the first processed reading's odometry pose,
        # with log-weight 0.
        poses = torch.as_tensor(pose, dtype=torch.float64, device=dev).expand(K, N, 3).clone()
        zeros = torch.zeros(K, N, dtype=torch.float64, device=dev)
        accumulators = self.cfg.match_target is MatchTarget.gmapping_mean
        maps = TileMaps(K * N, grid, dev, accumulators=accumulators)
        self.state = FilterState(poses, zeros.clone(), zeros.clone(), maps)
        self.grid = grid

    # ------------------------------------------------------------------ per reading
    def step(
        self, ranges: np.ndarray, odom: np.ndarray, stamp: float, frame: int | None = None
    ) -> ScanRecord | None:
        """Feed one reading: ``ranges (B,)`` metres, ``odom (3,)`` odometry pose of the robot base
        at ``stamp`` (s). Returns the scan's record when it was processed, else None."""
        with intra_op_threads(self._threads):
            return self._step(ranges, odom, stamp, frame)

    def _step(self, ranges, odom, stamp: float, frame: int | None) -> ScanRecord | None:
        if self._finished:
            raise SlamAnnError(
                "the filter finished its run (run() returns the result); build a new one"
            )
        ranges = np.asarray(ranges)
        if ranges.shape != self.angles.shape:
            raise ShapeError(
                f"scan has {ranges.shape} ranges, the filter was built for {self.angles.shape}"
            )
        odom = np.asarray(odom, dtype=np.float64)
        frame = self.readings if frame is None else frame
        if odom.shape != (3,) or not np.all(np.isfinite(odom)):
            # NaN poses would reach integer cell casts in the kernels.
            raise LogFormatError(
                f"reading {frame} (stamp {stamp}): odometry must be 3 finite numbers (x, y, yaw), "
                f"got {odom.tolist()}"
            )
        self.readings += 1
        velocity = None
        # GMapping samples the motion model at every reading, processed or not, from the odometry
        # increment in the previous odometry frame; the same increment over dt gives the
        # velocity a spinning head's beams are de-skewed with.
        if self._last_odom is not None:
            delta = relative(self._last_odom, odom)
            dt = stamp - self._last_stamp
            if dt > 0:
                velocity = delta / dt
            with self._timed("motion"):
                self._sample_motion(delta)
            # The gate accumulates travelled distance and turned angle, not the net displacement,
            # in Python floats as gate.processed_frames does, so both agree at a threshold.
            self._linear += float(math.hypot(delta[0], delta[1]))
            self._angular += abs(float(delta[2]))
        self._last_odom, self._last_stamp = odom, stamp
        cfg = self.cfg
        # The first reading is always processed (it starts the maps); after that GMapping's
        # strict ">" on either accumulated motion, or the time since the last processed scan.
        due = (
            self._count == 0
            or gate.MOTION_GATE(self._linear, cfg.linear_update)
            or gate.MOTION_GATE(self._angular, cfg.angular_update)
            or (
                cfg.temporal_update >= 0
                and gate.TEMPORAL_GATE(stamp - self._last_processed_stamp, cfg.temporal_update)
            )
        )
        if not due:
            return None
        with self._timed("prepare"):
            scan = prepare_scan(ranges, self.angles, self.laser, cfg, velocity, self.device)
        # The state is built lazily: the first processed scan's reach sizes the initial map when
        # no extent was given (online use).
        if self.state is None:
            self._init_state(odom, scan.reach)
        record = self._process(scan, stamp, frame)
        self._linear = self._angular = 0.0
        self._last_processed_stamp = stamp
        self._count += 1
        return record

    def _sample_motion(self, delta: np.ndarray) -> None:
        if self.state is None:
            return
        K, N = self.trials, self.cfg.particles
        # One draw of (K, N, 3) standard normals from each trial's own stream; sample_motion
        # scales them by GMapping's srr/srt/str/stt terms.
        noise = self.rng.normal(N * 3, stream="motion").view(K, N, 3)
        st = self.state
        st.poses = self.kernels.motion(
            st.poses, increment_and_std(delta, self.cfg, self.device), noise
        )

    def _process(self, scan, stamp: float, frame: int) -> ScanRecord:
        st, cfg = self.state, self.cfg
        K, N = st.trials, st.particles
        P = K * N
        dev = self.device
        ids = torch.arange(P, device=dev)
        resampled = torch.zeros(K, dtype=torch.bool, device=dev)
        parents = torch.arange(N, device=dev).expand(K, N).clone()
        score = torch.zeros(P, dtype=torch.float32, device=dev)
        accepted = torch.ones(P, dtype=torch.bool, device=dev)
        rounds = torch.zeros((), dtype=torch.int64, device=dev)
        # minimum_score = inf: mapping at given poses (odometry trusted), no matching at all.
        if self._count > 0 and scan.match_points.shape[0] > 0 and math.isfinite(cfg.minimum_score):
            poses = st.poses.reshape(P, 3)
            with self._timed("scan_match"):
                # GMapping's ScanMatcher::optimize per particle; a match scoring at most
                # minimum_score is dropped and the particle keeps its motion sample.
                sigma = prior_sigma(cfg, self._linear, self._angular)
                matched, score, rounds = self.kernels.scan_match(
                    st.maps, poses, scan.match_points, sigma
                )
                accepted = score > cfg.minimum_score
                poses = torch.where(accepted[:, None], matched, poses)
            with self._timed("likelihood"):
                # The weight update (eq. 6) at the final pose. log_weights restart at 0 when a
                # trial resamples; weight_sums never do: they pick the best particle at the end,
                # as GMapping's accumulated weight does.
                ll = self.kernels.score(st.maps, ids, poses, scan.match_points, loglik=True)
                ll = ll.to(torch.float64).reshape(K, N)
                st.poses = poses.reshape(K, N, 3)
                st.log_weights = st.log_weights + ll
                st.weight_sums = st.weight_sums + ll
            with self._timed("resample"):
                # GMapping tempers the accumulated log-weights by 1 / (ogain N) before
                # normalising, so one scan's likelihood cannot collapse the set at once; it
                # resamples only when Neff falls below resample_threshold * N (selective).
                log_wn = normalized_log_weights(st.log_weights, 1.0 / (cfg.ogain * N))
                neff = effective_sample_size(log_wn)
                resampled = neff < cfg.resample_threshold * N
                # Drawn for every trial at every matched scan, used or not, so each trial's
                # stream advances the same way in a batch as alone.
                offsets = self.rng.uniform(1, stream="resample")[:, 0]
                if bool(resampled.any()):  # the one host sync of this stage
                    parents = self._resample(log_wn, resampled, offsets)
        else:
            # No match (the first scan, or minimum_score = inf): weights are unchanged, but the
            # record still reports Neff.
            log_wn = normalized_log_weights(st.log_weights, 1.0 / (cfg.ogain * N))
            neff = effective_sample_size(log_wn)
        with self._timed("map_update"):
            self._integrate(scan)
        self.history.stamps.append(float(stamp))
        self.history.frames.append(int(frame))
        self.history.poses.append(st.poses.detach().clone())  # stays on the device until read
        # Parents per processed scan make the trajectory tree: a particle's path is read back
        # through its ancestors (trajectory()), not copied at every resampling.
        self.history.parents.append(parents)
        # Everything the record needs, in one device-to-host copy.
        packed = (
            torch.cat(
                [
                    neff.to(torch.float64),
                    resampled.to(torch.float64),
                    torch.exp(log_wn.max(dim=1).values).to(torch.float64),
                    score.reshape(K, N).mean(dim=1).to(torch.float64),
                    accepted.reshape(K, N).to(torch.float64).mean(dim=1),
                    rounds.reshape(1).to(torch.float64),
                ]
            )
            .cpu()
            .numpy()
        )
        record = ScanRecord(
            frame=int(frame),
            stamp=float(stamp),
            neff=packed[0:K],
            resampled=packed[K : 2 * K] > 0.5,
            best_weight=packed[2 * K : 3 * K],
            match_score=packed[3 * K : 4 * K].astype(np.float32),
            accepted=packed[4 * K : 5 * K].astype(np.float32),
            rounds=int(packed[5 * K]),
        )
        self.records.append(record)
        return record

    def _resample(
        self, log_wn: torch.Tensor, which: torch.Tensor, offsets: torch.Tensor
    ) -> torch.Tensor:
        """Resample the trials ``which (K,)`` with their draws ``offsets (K,)``; returns the
        parent slot of every new slot ``(K, N)`` (identity in trials left alone)."""
        st = self.state
        K, N = st.trials, st.particles
        # Survivors keep their slots, so a particle that survives keeps its random stream position
        # and its tile table row; only dead slots are overwritten.
        idx = keep_survivors_in_place(systematic_resample(log_wn, offsets))
        identity = torch.arange(N, device=self.device).expand(K, N)
        idx = torch.where(which[:, None], idx, identity)
        st.gather(idx, reset=which)
        return idx

    # ------------------------------------------------------------------ map update
    def _integrate(self, scan) -> None:
        st = self.state
        K, N = st.trials, st.particles
        P = K * N
        box = self._ensure_inside(scan.extent_points)
        # Writes stay within the match window (kernel_size cells) of the cells the scan touches,
        # so no map can newly own more tiles than that box holds: the C kernels allocate inside a
        # parallel loop and need the rows reserved first.
        halo = self.cfg.kernel_size + 1
        st.maps.reserve(P * tile_box_count(*box, halo))
        self.kernels.integrate(
            st.maps,
            st.poses.reshape(P, 3),
            scan.free_points,
            scan.hit_points,
            BORDER_CELLS,
            scan.free_beams,
        )

    def _ensure_inside(self, points: torch.Tensor) -> tuple[int, int, int, int]:
        """Grow the map (or fail) so every cell this scan touches, seen from every particle, lies
        inside it. ``points (E, 2)``: the scan's extent points. Returns the cell box
        ``(ix0, iy0, ix1, iy1)`` (end exclusive) on the final grid."""
        st = self.state
        P = st.trials * st.particles

        def cell_box() -> tuple[int, int, int, int]:
            g = st.grid
            origin = torch.tensor([g.origin_x, g.origin_y], dtype=torch.float64, device=self.device)
            rot, shift = grid_transform(st.poses.reshape(P, 3), origin, g.resolution)
            uv = to_cells(points, rot, shift).reshape(-1, 2)
            lo = uv.min(dim=0).values.floor().tolist()
            hi = uv.max(dim=0).values.floor().tolist()
            return int(lo[0]), int(lo[1]), int(hi[0]) + 1, int(hi[1]) + 1

        # A border of BORDER_CELLS is kept free of data: the match field's windows (and their
        # cells' windows) around every touched cell must stay inside the grid (rbpf/extent.py).
        ix0, iy0, ix1, iy1 = cell_box()
        b, grid = BORDER_CELLS, st.grid
        if ix0 < b or iy0 < b or ix1 > grid.width - b or iy1 > grid.height - b:
            if self.cfg.on_outside is OnOutside.error:
                raise SlamAnnError(
                    f"a scan reaches cells x {ix0}..{ix1}, y {iy0}..{iy1} outside the "
                    f"{grid.width}x{grid.height} map at {grid.extent} m "
                    "(slam.on_outside=error; use grow or a larger extent)"
                )
            self._grow(ix0, iy0, ix1, iy1)
            ix0, iy0, ix1, iy1 = cell_box()
        return ix0, iy0, ix1, iy1

    def _grow(self, ix0: int, iy0: int, ix1: int, iy1: int) -> None:
        """Move the maps to a larger grid, in whole tiles: the tile tables grow, tiles stay."""
        st = self.state
        g = st.grid
        b = BORDER_CELLS
        # Grow by at least map_margin beyond what the scan needs, so a robot driving out of the
        # map regrids once per margin, not at every scan.
        step = max(TILE, math.ceil(self.cfg.map_margin / g.resolution))

        def tiles(n: int) -> int:
            return -(-n // TILE)

        left = tiles(max(0, b - ix0) + step) if ix0 < b else 0
        bottom = tiles(max(0, b - iy0) + step) if iy0 < b else 0
        right = tiles(max(0, ix1 - (g.width - b)) + step) if ix1 > g.width - b else 0
        top = tiles(max(0, iy1 - (g.height - b)) + step) if iy1 > g.height - b else 0
        tw, th = st.maps.tiles_x, st.maps.tiles_y
        # Origins rounded to 1 nm: repeated growth must not accumulate float error into the
        # map_server origin a saved map reports.
        new_grid = GridSpec(
            round(g.origin_x - left * TILE * g.resolution, 9),
            round(g.origin_y - bottom * TILE * g.resolution, 9),
            g.resolution,
            (tw + left + right) * TILE,
            (th + bottom + top) * TILE,
        )
        st.maps.regrid(new_grid, left, bottom)
        self.grid = new_grid

    # ------------------------------------------------------------------ results
    def best_particles(self) -> np.ndarray:
        """``(K,)`` index of each trial's best particle (largest accumulated ``weight_sums``)."""
        return self.state.weight_sums.argmax(dim=1).cpu().numpy()

    def trajectory(self, trial: int, particle: int) -> Trajectory:
        """One particle's ancestry as poses at every processed scan (oldest first)."""
        return self.history.trajectory(trial, particle)

    def occupancy_map(self, trial: int, particle: int) -> OccupancyMap:
        """The particle's map as occupancy probability (hits / visits, NaN where unvisited),
        cropped to the tiles it has written (map_server origin and size follow the crop)."""
        maps = self.state.maps
        g = maps.grid
        p = int(trial) * self.state.particles + int(particle)
        ys, xs = torch.nonzero(maps.written(p), as_tuple=True)
        if not len(ys):
            return OccupancyMap(np.full(g.shape, np.nan, dtype=np.float32), g)
        box = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
        bw, bh = (box[2] - box[0]) * TILE, (box[3] - box[1]) * TILE
        # One row of tiles at a time: no full-size integer copy of the map is ever made.
        occ = torch.empty(bh, bw, dtype=torch.float32)
        for r, ty in enumerate(range(box[1], box[3])):
            row = maps.map_tiles(p, (box[0], ty, box[2], ty + 1))
            occ[r * TILE : (r + 1) * TILE] = occupancy(row, bw, TILE).cpu()
        crop = GridSpec(
            round(g.origin_x + box[0] * TILE * g.resolution, 9),
            round(g.origin_y + box[1] * TILE * g.resolution, 9),
            g.resolution,
            occ.shape[1],
            occ.shape[0],
        )
        return OccupancyMap(occ.cpu().numpy(), crop)

    def run(self, log: ScanLog, progress: bool = False) -> SlamResult:
        """Run every reading of ``log`` and return the best particle's map and path per trial."""
        if log.num_beams != self.angles.shape[0]:
            raise ShapeError(
                f"{log.source}: log has {log.num_beams} beams, the filter expects "
                f"{self.angles.shape[0]}"
            )
        # Offline the whole log is known: an extent from the odometry plus maximum range and
        # map_margin avoids growing the map during the run (growing still works if it is short).
        if self.grid is None:
            self.grid = extent_from_log(log, self.cfg)
        t0 = time.perf_counter()
        frames = range(log.num_scans)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(
                frames, desc="slam", unit="scan", dynamic_ncols=True, mininterval=1.0, disable=None
            )
            frames = bar
        for t in frames:
            rec = self.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
            if bar is not None and rec is not None:
                bar.set_postfix(processed=self._count, neff=f"{float(rec.neff.mean()):.1f}")
        if bar is not None:
            bar.close()
        return self.result(time.perf_counter() - t0, log.num_scans, finish=True)

    def result(
        self, wall_time: float = 0.0, readings: int | None = None, finish: bool = False
    ) -> SlamResult:
        """Collect the best particle of each trial into a ``SlamResult``. With ``finish`` (what
        ``run`` does at the end of the log) every other particle's map is dropped before the
        maps are read, so the K dense maps are built next to the best maps' tiles only, not
        next to the whole pool; the filter cannot be stepped after that."""
        if self.state is None:
            raise SlamAnnError("the filter has processed no scan yet")
        if self._finished:
            raise SlamAnnError("the filter finished its run: its other particles' maps are gone")
        best = self.best_particles()
        memory = self.state.maps.stats()  # the run's accounting, before anything is dropped
        trajs = [self.trajectory(k, int(best[k])) for k in range(self.trials)]
        if finish:
            rows = torch.arange(self.trials) * self.state.particles + torch.as_tensor(best)
            self.state.maps.retain(rows)
            self._finished = True
        maps = [self.occupancy_map(k, int(best[k])) for k in range(self.trials)]
        return SlamResult(
            grid=self.state.grid,
            trajectories=trajs,
            maps=maps,
            best_particles=best,
            records=list(self.records),
            timings=dict(self.timings),
            readings=self.readings if readings is None else readings,
            processed=self._count,
            wall_time=wall_time,
            occ_thresh=self.cfg.occ_thresh,
            seeds=[self.seed + k for k in range(self.trials)],
            memory=memory,
        )
