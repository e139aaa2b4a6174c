"""GMapping parity: each filter option on each log, like for like, as ``slam-ann-slam`` runs; JSON.

    python benchmarks/parity.py                               # every log x option, K=5 trials
    python benchmarks/parity.py --logs csail --options scan_centres beam_centres --trials 5
    python benchmarks/parity.py --logs intel_noisy corridor_loop --work runs/parity

Every run is one ``slam-ann-slam`` process (``trials=K seed=0``: K independent trials in one
batch, each its own random streams), measured from outside with ``os.wait4`` (CPU, wall, peak
RSS); ATE is the RMSE after SE(2) alignment of each trial's ``trajectory.tum``.

Options: ``slam.count`` (scan | beam) x ``slam.match_target`` (centres | mean_hits |
gmapping_mean). Logs (options differ only in those two; every other value is the
preset's, the same for every option):

- ``csail``: ``../shared/datasets/mit-csail.clf.gz``, ``slam=gmapping_carmen``, twice: with the
  default ``time_offset: auto`` and with ``time_offset: 0.0`` (as the original GMapping ran). Truth:
  ``mit-csail-reference.txt`` (poses matched within 0.05 s, interpolated with odometry). GMapping's
  own figure (30 particles, seeds 0-4): 0.186 +- 0.043 m.
- ``intel_noisy``: ``../shared/datasets/intel-corrected.log.gz`` with raw-like odometry made here
  (``noisy_intel``): the corrected FLASER poses are the truth; their scan-to-scan increments get
  seeded Gaussian noise and a small systematic error, then are integrated again.
- ``corridor_loop``, ``turtlebot3_world``: ``slam-ann-simulate sensor=lds01 seed=0`` (900 s and
  600 s), ``slam=lds01``; truth: the simulator's ``gt_trajectory.tum``.

A log whose file is missing is reported as skipped with the missing path.
"""

from __future__ import annotations

import argparse
import gzip
import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from memory import slam_command, wait4  # benchmarks/ is on sys.path when a script runs

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "datasets"
CSAIL = SHARED / "mit-csail.clf.gz"
CSAIL_REFERENCE = SHARED / "mit-csail-reference.txt"
INTEL = SHARED / "intel-corrected.log.gz"
GMAPPING_CSAIL = {"ate_rmse_m_mean": 0.186, "ate_rmse_m_std": 0.043, "seeds": 5}

OPTIONS = {  # name -> slam overrides
    "scan_centres": {"count": "scan", "match_target": "centres"},
    "beam_centres": {"count": "beam", "match_target": "centres"},
    "scan_mean_hits": {"count": "scan", "match_target": "mean_hits"},
    "beam_mean_hits": {"count": "beam", "match_target": "mean_hits"},
    # GMapping's own mean: an exact per-cell sum of hit points over an uncapped count
    "scan_gmapping_mean": {"count": "scan", "match_target": "gmapping_mean"},
    "beam_gmapping_mean": {"count": "beam", "match_target": "gmapping_mean"},
}
SIMULATED = {"corridor_loop": 900, "turtlebot3_world": 600}  # world -> duration_s
# Intel odometry noise, per scan-to-scan increment (d = translation m, a = |rotation| rad): the
# translation gets sigma = 0.05 d + 0.005 m per axis and a +2 % scale error, the rotation
# sigma = 0.05 a + 0.02 d + 0.002 rad and a 0.01 rad/m drift: a raw wheel odometry of the class
# the CARMEN logs were recorded with (GMapping's srr/srt/str/stt are 0.1 of the same terms).
INTEL_NOISE = {
    "trans_rel": 0.05,
    "trans_abs": 0.005,
    "scale": 0.02,
    "rot_rel": 0.05,
    "rot_per_m": 0.02,
    "rot_abs": 0.002,
    "drift_per_m": 0.01,
}
# A harsher odometry (the accuracy suite's second Intel input): about twice every noise term and a
# larger systematic error, a 5 % scale and a 0.02 rad/m heading drift.
INTEL_NOISE_HARSH = {
    "trans_rel": 0.10,
    "trans_abs": 0.01,
    "scale": 0.05,
    "rot_rel": 0.10,
    "rot_per_m": 0.04,
    "rot_abs": 0.004,
    "drift_per_m": 0.02,
}


def noisy_intel(
    src: Path, dst: Path, truth: Path, seed: int = 0, noise: dict | None = None
) -> None:
    """Write ``src``'s FLASER lines to ``dst`` with noisy odometry (``noise``, default
    ``INTEL_NOISE``: module doc) and the corrected poses to ``truth`` (``t x y theta``). ODOM
    lines are GMapping's corrected poses: dropped."""
    rng = np.random.default_rng(seed)
    lines = [ln.split() for ln in gzip.open(src, "rt") if ln.startswith("FLASER")]
    poses = []
    for tok in lines:
        n = int(tok[1])
        poses.append([float(v) for v in tok[2 + n : 5 + n]])
    true = np.asarray(poses)
    c = noise or INTEL_NOISE
    out = [true[0].copy()]
    for a, b in zip(true[:-1], true[1:], strict=True):
        ca, sa = np.cos(a[2]), np.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        lx, ly = ca * dx + sa * dy, -sa * dx + ca * dy
        dth = (b[2] - a[2] + np.pi) % (2 * np.pi) - np.pi
        d = float(np.hypot(lx, ly))
        st = c["trans_rel"] * d + c["trans_abs"]
        lx, ly = (
            (1 + c["scale"]) * lx + rng.normal(0, st),
            (1 + c["scale"]) * ly + rng.normal(0, st),
        )
        sr = c["rot_rel"] * abs(dth) + c["rot_per_m"] * d + c["rot_abs"]
        dth = dth + c["drift_per_m"] * d + rng.normal(0, sr)
        p = out[-1]
        cp, sp = np.cos(p[2]), np.sin(p[2])
        out.append(np.array([p[0] + cp * lx - sp * ly, p[1] + sp * lx + cp * ly, p[2] + dth]))
    odo = np.asarray(out)
    odo[:, 2] = (odo[:, 2] + np.pi) % (2 * np.pi) - np.pi
    with open(dst, "w") as f:
        for tok, pose in zip(lines, odo, strict=True):
            n = int(tok[1])
            vals = [f"{v:.6f}" for v in pose]
            f.write(" ".join(tok[: 2 + n] + vals + vals + tok[8 + n :]) + "\n")
    with open(truth, "w") as f:
        f.write("# t x y theta: GMapping's corrected Intel poses\n")
        last = -np.inf
        for tok, pose in zip(lines, true, strict=True):
            n = int(tok[1])
            if float(tok[8 + n]) <= last:  # the log's out-of-order lines (the reader drops them)
                continue
            last = float(tok[8 + n])
            f.write(f"{tok[8 + n]} {pose[0]:.6f} {pose[1]:.6f} {pose[2]:.6f}\n")


def simulate(world: str, duration: int, folder: Path) -> Path:
    """A simulated lds01 run of ``world`` (seed 0) in ``folder`` (reused when present)."""
    if not (folder / "gt_trajectory.tum").is_file():
        exe = Path(sys.executable).with_name("slam-ann-simulate")
        wait4(
            [
                str(exe),
                f"world={world}",
                "sensor=lds01",
                f"duration_s={duration}",
                "seed=0",
                f"out={folder}",
            ]
        )
    return folder


def cases(names: list[str], work: Path) -> list[dict]:
    """``(name, input, truth, slam preset, extra overrides)`` of each requested log."""
    out = []
    for name in names:
        if name in ("csail", "csail_offset0"):
            offset = [] if name == "csail" else ["input_opts.time_offset=0.0"]
            out.append(
                dict(
                    name=name,
                    input=CSAIL,
                    truth=CSAIL_REFERENCE,
                    slam="gmapping_carmen",
                    extra=offset,
                    interpolate=True,
                )
            )
        elif name == "intel_noisy":
            if not INTEL.is_file():
                out.append(dict(name=name, skipped=f"{INTEL} absent"))
                continue
            log, truth = work / "intel_noisy.clf", work / "intel_truth.txt"
            if not log.is_file():
                noisy_intel(INTEL, log, truth)
            out.append(
                dict(
                    name=name,
                    input=log,
                    truth=truth,
                    slam="gmapping_carmen",
                    extra=["input_opts.carmen.out_of_order=drop"],
                    interpolate=True,
                )
            )
        elif name in SIMULATED:
            folder = simulate(name, SIMULATED[name], work / name)
            out.append(
                dict(
                    name=name,
                    input=folder / "bag",
                    truth=folder / "gt_trajectory.tum",
                    slam="lds01",
                    extra=[],
                    interpolate=False,
                )
            )
        else:
            raise SystemExit(f"error: --logs: unknown log {name!r}")
    for c in out:
        if "skipped" not in c and not Path(c["input"]).exists():
            c["skipped"] = f"{c['input']} absent"
    return out


def ates(case: dict, out_dir: Path, trials: int) -> list[float]:
    """Each trial's ATE RMSE (m) against the case's truth."""
    from slam_ann.eval.trajectory_metrics import ate
    from slam_ann.io.reference import read_reference_trajectory
    from slam_ann.io.tum import read_tum

    truth = Path(case["truth"])
    ref = read_tum(truth) if truth.suffix == ".tum" else read_reference_trajectory(truth)
    folders = [out_dir] if trials == 1 else [out_dir / f"trial_{k}" for k in range(trials)]
    return [
        ate(
            read_tum(f / "trajectory.tum"),
            ref,
            max_dt=0.05,
            align="se2",
            interpolate_reference=case["interpolate"],
        ).rmse
        for f in folders
    ]


def run(case: dict, option: str, trials: int, work: Path) -> dict:
    """One ``slam-ann-slam`` process for ``case`` under ``option``."""
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        sets = [f"slam.{k}={v}" for k, v in OPTIONS[option].items()]
        cmd = [
            *slam_command(),
            f"input={case['input']}",
            f"out={tmp}/run",
            f"slam={case['slam']}",
            f"trials={trials}",
            "seed=0",
            *sets,
            *case["extra"],
        ]
        measured = wait4(cmd)
        errs = ates(case, Path(tmp) / "run", trials)
        summary = json.loads((Path(tmp) / "run" / "slam.json").read_text())
    res = {
        "log": case["name"],
        "option": option,
        "ate_rmse_m": errs,
        "ate_rmse_m_mean": statistics.mean(errs),
        "ate_rmse_m_max": max(errs),
        "processed": summary.get("processed"),
        "time_offset_s": ((summary.get("input") or {}).get("time_offset") or {}).get("value_s"),
        **measured,
    }
    print(
        f"{case['name']:>16} {option:>18}: ATE mean {res['ate_rmse_m_mean']:.3f} max "
        f"{res['ate_rmse_m_max']:.3f} m, {measured['cpu_s']:.0f} s CPU",
        file=sys.stderr,
    )
    return res


def main() -> None:
    """Run the grid and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--logs", nargs="+", default=["csail", "csail_offset0", "intel_noisy", *SIMULATED]
    )
    ap.add_argument("--options", nargs="+", default=list(OPTIONS), choices=list(OPTIONS))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--work", type=Path, default=None, help="folder for generated logs (kept)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="slam-ann-parity-"))
    work.mkdir(parents=True, exist_ok=True)
    report = {"trials": args.trials, "gmapping_csail": GMAPPING_CSAIL, "runs": [], "skipped": {}}
    for case in cases(args.logs, work):
        if "skipped" in case:
            report["skipped"][case["name"]] = case["skipped"]
            continue
        for option in args.options:
            report["runs"].append(run(case, option, args.trials, work))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
