"""Laser-odometry lag estimation (``time_offset: auto``) on real and simulated logs; JSON.

    python benchmarks/lag.py                      # CSAIL, Intel, and four simulated bags
    python benchmarks/lag.py --no-sim             # the CARMEN logs only
    python benchmarks/lag.py --sim-dir runs/lag   # keep the simulated bags there

For each log: the raw estimate (s, sign of ``input_opts.time_offset``), its standard error, the
value applied (the estimate when ``|estimate| > z * standard error``, else 0.0; LagOptions), its
diagnostics (``ScanLog.meta["time_offset"]``), the estimator's own time and the whole read's
time; one line per log on stderr, then the JSON on stdout. Simulated bags (``slam-ann-simulate``,
seed 0) have no lag: the estimate should be within 0.02 s of 0 and 0.0 applied. The MIT CSAIL
log should give about -0.1 s (datasets/README.md), applied. The Intel log here is GMapping's
corrected output: its poses are scan-matched, not odometry, so what it shows is GMapping's own
pose timing, not a sensor lag.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATASETS = HERE.parent.parent / "shared" / "datasets"
SIMULATED = [  # (world, sensor, duration_s): the default routes, driven to their end
    ("corridor_loop", "lds01", 900),
    ("corridor_loop", "gazebo", 900),
    ("turtlebot3_world", "lds01", 600),
    ("turtlebot3_world", "gazebo", 600),
]


def measure(path: Path, drop_out_of_order: bool = False) -> dict:
    """Read ``path`` with ``time_offset: auto`` and return the estimate, diagnostics and times
    (``drop_out_of_order``: the Intel log has laser lines whose timestamp goes back)."""
    from slam_ann.io.config import CarmenOptions, InputConfig
    from slam_ann.io.open import open_log

    carmen = CarmenOptions(out_of_order="drop" if drop_out_of_order else "error")
    t0 = time.perf_counter()
    log = open_log(path, InputConfig(carmen=carmen))
    meta = dict(log.meta["time_offset"])
    return {
        "scans": log.num_scans,
        "duration_s": round(log.duration, 1),
        "estimate_s": meta.pop("best_s"),
        "standard_error_s": meta.pop("standard_error_s"),
        "applied_s": meta.pop("value_s"),
        "applied": meta.pop("applied"),
        "estimator_s": meta.pop("seconds"),
        "read_s": time.perf_counter() - t0,
        **meta,
    }


def _line(name: str, row: dict) -> str:
    """One line: raw estimate, standard error, applied value (s)."""
    if "skipped" in row:
        return f"{name:28s} skipped: {row['skipped']}"

    def s(v):
        return "     n/a" if v is None else f"{v:+.4f}"

    return (
        f"{name:28s} estimate {s(row['estimate_s'])} s  standard error "
        f"{s(row['standard_error_s'])[1:]}"
        f" s  applied {s(row['applied_s'])} s  ({row['informative_pairs']} informative pairs, "
        f"{row['blocks']} blocks){'' if row['fallback'] is None else '; ' + row['fallback']}"
    )


def main() -> None:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--no-sim", action="store_true", help="skip the simulated bags")
    ap.add_argument("--sim-dir", type=Path, default=None, help="where to simulate (default: tmp)")
    args = ap.parse_args()
    report: dict[str, dict] = {}
    for name, file in (("mit_csail", "mit-csail.clf.gz"), ("intel", "intel-corrected.log.gz")):
        path = DATASETS / file
        found = path.is_file()
        report[name] = measure(path, name == "intel") if found else {"skipped": f"{path} absent"}
    if not args.no_sim:
        with tempfile.TemporaryDirectory() as tmp:
            root = args.sim_dir or Path(tmp)
            for world, sensor, duration in SIMULATED:
                out = root / f"{world}_{sensor}"
                t0 = time.perf_counter()
                if not (out / "bag").exists():
                    subprocess.run(
                        [
                            sys.executable,
                            "-m",
                            "slam_ann.cli.simulate",
                            f"world={world}",
                            f"sensor={sensor}",
                            f"duration_s={duration}",
                            "seed=0",
                            f"out={out}",
                        ],
                        check=True,
                        capture_output=True,
                    )
                sim_s = time.perf_counter() - t0
                report[f"sim_{world}_{sensor}"] = {**measure(out / "bag"), "simulate_s": sim_s}
    for name, row in report.items():
        print(_line(name, row), file=sys.stderr)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
