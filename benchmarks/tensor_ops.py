"""Tensor operations dispatched per processed scan by the torch RBPF, split by stage; JSON.

    python benchmarks/tensor_ops.py                         # CSAIL and a simulated LDS-01 run
    python benchmarks/tensor_ops.py --inputs csail --trials 1 --particles 30 --readings 300
    python benchmarks/tensor_ops.py --set chunk_samples=64000000   # a slam config field

On an accelerator an eager tensor program pays at least one kernel launch and Python dispatch
per operation however small its tensors, so operations per processed scan set a floor on the
time per scan that no batch size lowers. This counts every aten operation the filter dispatches
(a ``TorchDispatchMode`` around ``RBPF.run`` with ``backend=torch`` on the CPU, so the count is
the device program's and any machine can track it), attributed to the filter's stages (motion,
prepare, scan match, likelihood, resample, map update and within it the match-field update;
"other" is the rest of the step; the end of the run, once per run, is counted apart), at each
K (trials) x N (particles) asked for. The budget the tensor path is held to is operations per
processed scan that do not grow with K or N. Of those, ``kernel_ops`` are the ones that run a
kernel (a view only writes metadata on the host) and ``host_syncs`` the ones after which the host
waits for the device (a scalar read, a data-sized output such as ``nonzero``, boolean-mask
indexing); on a GPU each sync also ends the overlap of host and device.

Inputs: ``csail`` (``../shared/datasets/mit-csail.clf.gz``, ``slam=gmapping_carmen``; skipped
with the missing file's name) and ``lds01`` (turtlebot3_world driven by ``slam-ann-simulate``
with the LDS-01 model, ``slam=lds01``), each cut to its first ``--readings`` readings.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
CSAIL = HERE.parent.parent / "shared" / "datasets" / "mit-csail.clf.gz"


def load_input(name: str, readings: int, work: Path):
    """``(ScanLog cut to its first readings, preset)``, or ``(None, why)`` when skipped."""
    from slam_ann.io.carmen import read_carmen
    from slam_ann.io.open import open_log

    if name == "csail":
        if not CSAIL.exists():
            return None, f"missing {CSAIL}"
        log, preset = read_carmen(CSAIL, max_range=80.0, time_offset=0.0), "gmapping_carmen"
    elif name == "lds01":
        out = work / "sim"
        exe = Path(sys.executable).with_name("slam-ann-simulate")
        subprocess.run(
            [str(exe), "world=turtlebot3_world", "sensor=lds01", "seed=0", f"out={out}"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        log, preset = open_log(out / "bag"), "lds01"
    else:
        raise SystemExit(f"error: --inputs: unknown input {name!r} (csail, lds01)")
    return log.select(slice(0, readings)), preset


# Operations whose result the host must wait for on a device: a scalar read, or an output whose
# size depends on the data.
SYNC_OPS = frozenset({"_local_scalar_dense", "nonzero", "_unique2", "unique_dim", "masked_select"})


def is_sync(func, args) -> bool:
    """Whether ``func(*args)`` makes the host wait for the device (see ``SYNC_OPS``; indexing
    with a boolean mask runs a ``nonzero`` inside it)."""
    name = func.overloadpacket.__name__
    if name in SYNC_OPS:
        return True
    if name in ("index", "index_put", "index_put_", "_index_put_impl_"):
        import torch

        indices = args[1] if len(args) > 1 else ()
        return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in indices)
    return False


class OpCounter:
    """A ``TorchDispatchMode`` that counts aten operations per stage and per operator, and
    separately the ones that launch a kernel (not views: a view only makes new metadata, on the
    host) and the host synchronisations (``is_sync``)."""

    def __init__(self):
        # TorchDispatchMode is documented under this module name; torch has no public alias
        # (torch.overrides' TorchFunctionMode sees torch functions, not the aten operations).
        from torch.utils._python_dispatch import TorchDispatchMode

        counter = self

        class _Mode(TorchDispatchMode):
            def __torch_dispatch__(self, func, types, args=(), kwargs=None):
                if counter.hidden:
                    return func(*args, **(kwargs or {}))
                counter.by_stage[counter.stage] += 1
                counter.by_op[func.overloadpacket.__name__] += 1
                if not func.is_view:
                    counter.kernels[counter.stage] += 1
                if is_sync(func, args):
                    counter.syncs[counter.stage] += 1
                return func(*args, **(kwargs or {}))

        self.mode = _Mode()
        self.stage = "other"
        self.hidden = False  # inside a region a CUDA graph replays: not dispatched one by one
        self.by_stage: Counter[str] = Counter()
        self.by_op: Counter[str] = Counter()
        self.kernels: Counter[str] = Counter()
        self.syncs: Counter[str] = Counter()
        self.replays: Counter[str] = Counter()  # graph replays per stage (graph program)


def replay_region(kernels, counter: OpCounter) -> None:
    """Give ``kernels`` the graph program (``slam.cuda_graphs``) uncaptured: the scan match, the
    motion step and, where it applies, the fixed-size map update from their static buffers, each
    run of a captured region counted as one operation of ``counter``. A map-update part's first
    run of a shape set runs uncaptured on a device too (a capture records without running), so
    its operations count one by one."""
    from slam_ann.rbpf.graphs import GraphedFunction, GraphedMatch, GraphedUpdate
    from slam_ann.rbpf.kernels import fixed_update_applies

    def counted(region, replays=lambda args: True):
        def replay(*args, **kwargs):
            if not replays(args):
                return region(*args, **kwargs)
            counter.by_stage[counter.stage] += 1
            counter.kernels[counter.stage] += 1
            counter.by_op["cuda_graph_replay"] += 1
            counter.replays[counter.stage] += 1
            counter.hidden = True
            try:
                return region(*args, **kwargs)
            finally:
                counter.hidden = False

        return replay

    kernels.compact = False
    graphs = kernels.graphs = GraphedMatch(kernels, capture=False)
    graphs._run = counted(graphs._run)
    motion = kernels.motion = GraphedFunction(kernels.motion, capture=False)
    motion._run = counted(motion._run)
    if fixed_update_applies(kernels.cfg):
        update = kernels.update = GraphedUpdate(kernels, capture=False)
        # _run(u, part, fn, fresh): a fresh shape set runs its operations one by one.
        update._run = counted(update._run, lambda args: not args[3])


def count(
    log, preset: str, trials: int, particles: int, program: str = "eager", overrides=None
) -> dict:
    """Run the torch RBPF over ``log`` under an ``OpCounter``; per-scan counts by stage.

    ``program``: ``eager`` (as ``backend=torch`` runs on the CPU) or ``graphs``, the program
    ``slam.cuda_graphs`` runs on CUDA: the masked climb from the graph's static buffers
    (``slam_ann.rbpf.graphs``), uncaptured here, with everything inside the captured region
    counted as the one graph replay the host dispatches there (the copies in and out count
    one by one). ``overrides``: slam config fields for this run (``{"chunk_samples": ...}``)."""
    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.presets import slam_config

    cfg = slam_config(preset, **{**(overrides or {}), "particles": particles})
    rbpf = RBPF(cfg, log.laser, log.angles, trials=trials, seed=0, backend="torch")
    counter = OpCounter()
    if program == "graphs":
        replay_region(rbpf.kernels, counter)
    elif program != "eager":
        raise SystemExit(f"error: --programs: unknown program {program!r} (eager, graphs)")
    # The filter's own stage timer marks the stage boundaries; wrapping it attributes each
    # operation to the stage it serves without a hook in the filter's hot path.
    timed = rbpf._timed

    @contextmanager
    def staged(stage: str):
        before, counter.stage = counter.stage, stage
        try:
            with timed(stage):
                yield
        finally:
            counter.stage = before

    rbpf._timed = staged
    # The hill climb's rounds per scan (the most any particle took) multiply the scan match's
    # operations; kept as tensors and read after the run, so reading them adds no counted op.
    rounds = []
    climb = rbpf.kernels.scan_match

    def scan_match(*args, **kwargs):
        out = climb(*args, **kwargs)
        rounds.append(out[2])
        return out

    rbpf.kernels.scan_match = scan_match
    # The end of the run (each trial's best map built and copied to the host) is counted apart:
    # it happens once per run and per trial, not per scan.
    collect = rbpf.result

    def result_of_run(*args, **kwargs):
        counter.stage = "finish"
        try:
            return collect(*args, **kwargs)
        finally:
            counter.stage = "other"

    rbpf.result = result_of_run
    # The match-field update is a part of the map update: its own stage here.
    from slam_ann.grid import occupancy

    targets = occupancy.recompute_targets

    def match_field(*args, **kwargs):
        before, counter.stage = counter.stage, "match_field"
        try:
            return targets(*args, **kwargs)
        finally:
            counter.stage = before

    occupancy.recompute_targets = match_field
    t0 = time.perf_counter()
    try:
        with counter.mode:
            result = rbpf.run(log)
    finally:
        occupancy.recompute_targets = targets
    wall = time.perf_counter() - t0
    processed = max(result.processed, 1)
    matched = [int(r) for r in rounds]
    finish = counter.by_stage.pop("finish", 0)
    finish_kernels = counter.kernels.pop("finish", 0)
    counter.syncs.pop("finish", 0)
    return {
        "program": program,
        "trials": trials,
        "particles": particles,
        "readings": log.num_scans,
        "processed": result.processed,
        "ops_total": sum(counter.by_stage.values()),
        "ops_per_processed_scan": round(sum(counter.by_stage.values()) / processed, 1),
        "per_scan_by_stage": {
            k: round(v / processed, 1) for k, v in sorted(counter.by_stage.items())
        },
        "run_end_ops": finish,
        "run_end_kernel_ops": finish_kernels,
        "kernel_ops_per_processed_scan": round(sum(counter.kernels.values()) / processed, 1),
        "view_ops_per_processed_scan": round(
            (sum(counter.by_stage.values()) - sum(counter.kernels.values())) / processed, 1
        ),
        "host_syncs_per_processed_scan": round(sum(counter.syncs.values()) / processed, 1),
        "host_syncs_by_stage": {
            k: round(v / processed, 1) for k, v in sorted(counter.syncs.items())
        },
        "climb_rounds_per_matched_scan": round(sum(matched) / max(len(matched), 1), 1),
        "scan_match_ops_per_round": round(counter.by_stage["scan_match"] / max(sum(matched), 1), 1),
        "graph_replays": counter.by_op["cuda_graph_replay"],
        "graph_replays_by_stage": dict(sorted(counter.replays.items())),
        "top_ops": dict(counter.by_op.most_common(12)),
        "wall_s": round(wall, 1),
    }


def parse_sets(items: list[str]) -> dict:
    """``["chunk_samples=64000000", ...]`` as ``{"chunk_samples": 64000000}`` (values as YAML)."""
    import yaml

    out = {}
    for item in items:
        field, eq, value = item.partition("=")
        if not eq or not field:
            raise SystemExit(f"error: --set: expected FIELD=VALUE, got {item!r}")
        out[field] = yaml.safe_load(value)
    from slam_ann.errors import ConfigError
    from slam_ann.rbpf.presets import slam_config

    try:  # checked before any input is read or simulated
        slam_config("gmapping", **out)
    except ConfigError as err:
        raise SystemExit(f"error: --set: {err}") from None
    return out


def main() -> None:
    """Count operations for every input x K x N asked for; print JSON."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--inputs", nargs="+", default=["csail", "lds01"])
    ap.add_argument("--trials", nargs="+", type=int, default=[1, 10])
    ap.add_argument("--particles", nargs="+", type=int, default=[30, 100])
    ap.add_argument("--readings", type=int, default=300, help="first readings of each input")
    ap.add_argument(
        "--programs", nargs="+", default=["eager", "graphs"], help="eager and/or graphs (see count)"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a slam config field for every run (GMappingConfig name, YAML value)",
    )
    args = ap.parse_args()
    overrides = parse_sets(args.set)
    import torch

    torch.set_num_threads(1)  # the count does not depend on threads; the wall figure does
    report = {"overrides": overrides, "inputs": {}, "skipped": {}}
    with tempfile.TemporaryDirectory(prefix="slam-ann-ops-") as tmp:
        for name in args.inputs:
            log, preset = load_input(name, args.readings, Path(tmp))
            if log is None:
                report["skipped"][name] = preset
                continue
            rows = []
            for program, k, n in itertools.product(args.programs, args.trials, args.particles):
                row = count(log, preset, k, n, program, overrides)
                print(
                    f"tensor_ops: {name} {program} K={k} N={n}: "
                    f"{row['ops_per_processed_scan']} ops per processed scan ({row['wall_s']} s)",
                    file=sys.stderr,
                )
                rows.append(row)
            report["inputs"][name] = {"preset": preset, "runs": rows}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
