"""Self-calibration where it is needed: raw vs wall-calibrated vs self-calibrated over generated
buildings and bias sizes; prints JSON, writes a table and a plot.

    python benchmarks/selfcal_buildings.py --root runs/selfcal_buildings          # 8 x 3 gains
    python benchmarks/selfcal_buildings.py --root runs/sb --buildings 4 5 --gains 4 --trials 10
    python benchmarks/selfcal_buildings.py --root runs/sb_sub --extra "submaps.travel=8" \
        --baseline runs/selfcal_buildings                    # an option, paired with the defaults

Per building ``s`` (``world=generated world.seed=s``, a ``--size`` floor, default 24 x 15 m: a
ward of 20-25 m corridors whose whole route is a drive of about 15 minutes; ``--size 0 0``: the
family's own draw, up to 80 x 50 m and hour-long routes; LDS-01 unit ``s``) and bias gain ``g``
(``sensor.noise.bias_gain``), every step a console command as a user runs it (``benchmarks/
reach.py``'s steps, resumable: a step whose output exists is skipped; ``--force`` redoes all):

1. **wall**: the unit's wall protocol (``slam-ann-calibrate``), an LM corrector of the default
   width, exported;
2. **self**: a drive of the building with noise seed ``--selfcal-seed``, self-calibrated by
   ``slam-ann-selfcal`` with its defaults (and ``--extra`` options);
3. **evaluate**: a second drive (noise seed 0) and ``slam-ann-evaluate`` with
   ``correctors=[wall:..,self:..]``, ``--trials`` paired trials of each condition.

Per (building, gain): each condition's loops closed, mean ATE, occupied MapScore and diverged
trials (``slam_ann.eval.divergence``), and the self-calibrated condition paired with raw (ATE
and occupied MapScore differences, bootstrap interval, sign-flip p); with ``--baseline`` (another
run's root, e.g. the defaults') also paired with that run's self-calibrated trials, and in
``vs_baseline`` the rows where the two differ significantly (Holm over the rows).
The acceptance checks, in ``checks``: at gains above 1, on the buildings
where raw SLAM misses a loop, the self-calibrated corrector closes at least as many loops as the
wall-calibrated one less one trial in ten (on at least ``--share`` of them) and never fewer
than raw; at gain 1, no building's paired ATE or occupied MapScore significantly worse than raw
(sign-flip tests, Holm over the buildings). Output: ``<root>/selfcal_buildings.{json,md,png}``;
``--publish`` copies them into ``benchmarks/results/`` and ``benchmarks/figures/``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from reach import (  # noqa: E402
    CONDITIONS,
    LABELS,
    Steps,
    evaluate_drive,
    fmt,
    self_corrector,
    sensor_args,
    wall_corrector,
)

from slam_ann.eval.divergence import DivergenceRule  # noqa: E402
from slam_ann.eval.paired import ALPHA  # noqa: E402
from slam_ann.eval.stats import bootstrap_mean_ci, holm, sign_flip_p  # noqa: E402


def trial_figures(report: dict, condition: str) -> dict[int, dict]:
    """Per seed: ATE RMSE (m), occupied MapScore, whether the loop closed (None: no loop) and
    the revisit errors (m) the divergence rule reads."""
    out = {}
    for t in report["conditions"][condition]["trials"]:
        lc = t.get("loop_closure") or {}
        out[t["seed"]] = {
            "ate": (t.get("ate") or {}).get("rmse"),
            "occupied": t["mapscore"]["occupied"],
            "closed": lc.get("closed") if lc.get("applicable") else None,
            "loop_errors": lc.get("trans_errors") if lc.get("applicable") else None,
        }
    return out


def diverged(per: dict[str, dict[int, dict]], rule: DivergenceRule) -> dict[str, int]:
    """Diverged trials per condition (``DivergenceRule``; its ATE threshold from the median over
    every condition's trials, so all are judged alike)."""
    ates = [t["ate"] for trials in per.values() for t in trials.values() if t["ate"] is not None]
    threshold = rule.ate_threshold(ates)
    return {
        c: sum(
            rule.diverged(
                float("nan") if t["ate"] is None else t["ate"], t["loop_errors"], threshold
            )
            for t in trials.values()
        )
        for c, trials in per.items()
    }


def paired(a: dict[int, dict], b: dict[int, dict], key: str) -> dict:
    """B - A on ``key`` over the seeds both have: mean with its interval, sign-flip p."""
    d = [
        b[s][key] - a[s][key]
        for s in a
        if s in b and a[s][key] is not None and b[s][key] is not None
    ]
    return {"pairs": len(d), "diff": bootstrap_mean_ci(d).to_json(), "p": sign_flip_p(d)}


def summarise(report: dict, baseline: dict | None = None) -> dict:
    """One (building, gain)'s figures: per condition, self against raw, and with ``baseline``
    (the same building and gain's report from another run of this benchmark, e.g. without
    ``--extra``) self against the baseline's self, paired by seed."""
    per = {c: trial_figures(report, c) for c in CONDITIONS}
    div = diverged(per, DivergenceRule())
    out: dict = {"conditions": {}}
    for c, trials in per.items():
        closed = [t["closed"] for t in trials.values() if t["closed"] is not None]
        ates = [t["ate"] for t in trials.values() if t["ate"] is not None]
        out["conditions"][c] = {
            "trials": len(trials),
            "loops_closed": sum(closed),
            "loops_total": len(closed),
            "ate_mean_m": sum(ates) / len(ates) if ates else None,
            "occupied_mean": sum(t["occupied"] for t in trials.values()) / len(trials),
            "diverged": div[c],
        }
    raw, self_ = per["without_corrector"], per["with_self"]
    out["self_vs_raw"] = {
        "ate_m": paired(raw, self_, "ate"),
        "occupied": paired(raw, self_, "occupied"),
    }
    if baseline is not None:
        base = trial_figures(baseline, "with_self")
        closed = [t["closed"] for t in base.values() if t["closed"] is not None]
        out["self_vs_baseline_self"] = {
            "baseline_loops_closed": sum(closed),
            "ate_m": paired(base, self_, "ate"),
            "occupied": paired(base, self_, "occupied"),
        }
    return out


def checks(rows: list[dict], share: float) -> dict:
    """The acceptance checks over ``rows`` (one per building and gain)."""
    hard = [r for r in rows if r["gain"] > 1]
    needs = [r for r in hard if _closed(r, "without_corrector") < _total(r, "without_corrector")]
    as_wall = [
        r
        for r in needs
        if _closed(r, "with_self") >= _closed(r, "with_wall") - _total(r, "with_wall") / 10
    ]
    below_raw = [
        f"gen{r['building']} gain {r['gain']:g}"
        for r in hard
        if _closed(r, "with_self") < _closed(r, "without_corrector")
    ]
    control = [r for r in rows if r["gain"] == 1]
    # Worse: ATE up or occupied MapScore down; one-sided tests from the two-sided sign flips.
    worse = []
    for key, sign in (("ate_m", 1), ("occupied", -1)):
        p = [
            r["self_vs_raw"][key]["p"] / 2
            if sign * r["self_vs_raw"][key]["diff"]["estimate"] > 0
            else 1.0
            for r in control
        ]
        for r, bad in zip(control, holm(p, ALPHA), strict=True):
            if bad:
                worse.append(f"gen{r['building']} {key}")
    ok_share = len(as_wall) / len(needs) if needs else None
    return {
        "buildings_where_raw_misses_loops": len(needs),
        "self_closes_as_wall_less_one_in_ten": len(as_wall),
        "share": ok_share,
        "share_needed": share,
        "self_below_raw": below_raw,
        "gain1_significantly_worse": worse,
        "pass": (ok_share is None or ok_share >= share) and not below_raw and not worse,
    }


def vs_baseline(rows: list[dict]) -> dict:
    """Where this run's self-calibration differs significantly from the baseline's (sign-flip
    tests, Holm over all rows, per figure): ``better`` and ``worse`` lists per figure."""
    out = {}
    for key, sign in (("ate_m", -1), ("occupied", 1)):
        d = [r["self_vs_baseline_self"][key] for r in rows]
        flags = holm([x["p"] for x in d], ALPHA)
        names = [f"gen{r['building']} gain {r['gain']:g}" for r in rows]
        est = [x["diff"]["estimate"] for x in d]
        out[key] = {
            "better": [n for n, f, e in zip(names, flags, est, strict=True) if f and sign * e > 0],
            "worse": [n for n, f, e in zip(names, flags, est, strict=True) if f and sign * e < 0],
            "mean_diff": sum(est) / len(est) if est else None,
        }
    return out


def _closed(r: dict, c: str) -> int:
    return r["conditions"][c]["loops_closed"]


def _total(r: dict, c: str) -> int:
    return r["conditions"][c]["loops_total"]


def table(rows: list[dict]) -> str:
    """One row per (building, gain): loops closed and ATE per condition, self - raw."""
    head = " | ".join(f"{LABELS[c]}: loops, ATE (m), occupied, diverged" for c in CONDITIONS)
    base = any("self_vs_baseline_self" in r for r in rows)
    extra = " self - baseline self ATE (m) [95 % CI] |" if base else ""
    lines = [
        f"| building | gain | {head} | self - raw ATE (m) [95 % CI] |{extra}",
        "|---|---|" + "---|" * len(CONDITIONS) + "---|" + ("---|" if base else ""),
    ]
    for r in rows:
        cells = []
        for c in CONDITIONS:
            v = r["conditions"][c]
            cells.append(
                f"{v['loops_closed']}/{v['loops_total']}, {fmt(v['ate_mean_m'], '.3f')}, "
                f"{fmt(v['occupied_mean'], '.3f')}, {v['diverged']}"
            )
        cells.append(_interval(r["self_vs_raw"]["ate_m"]["diff"]))
        if base:
            cells.append(_interval(r["self_vs_baseline_self"]["ate_m"]["diff"]))
        lines.append(f"| gen{r['building']} | {r['gain']:g} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def _interval(d: dict) -> str:
    return f"{fmt(d['estimate'], '+.3f')} [{fmt(d['low'], '+.3f')}, {fmt(d['high'], '+.3f')}]"


def plot(rows: list[dict], path: Path) -> None:
    """Loops closed (share of trials) per building, one panel per gain, a bar per condition."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gains = sorted({r["gain"] for r in rows})
    fig, axes = plt.subplots(1, len(gains), figsize=(4.5 * len(gains), 3.2), squeeze=False)
    for ax, g in zip(axes[0], gains, strict=True):
        sel = [r for r in rows if r["gain"] == g]
        for k, c in enumerate(CONDITIONS):
            share = [_closed(r, c) / max(1, _total(r, c)) for r in sel]
            ax.bar([i + 0.27 * (k - 1) for i in range(len(sel))], share, 0.27, label=LABELS[c])
        ax.set_xticks(range(len(sel)), [f"gen{r['building']}" for r in sel], rotation=45)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"bias gain {g:g}")
        ax.set_ylabel("loops closed (share of trials)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    """Run every (building, gain) and write the results."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("runs/selfcal_buildings"))
    ap.add_argument("--buildings", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--gains", type=float, nargs="+", default=[1.0, 2.0, 4.0])
    ap.add_argument("--size", type=float, nargs=2, default=[24.0, 15.0], help="m; 0 0: drawn")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--selfcal-seed", type=int, default=100)
    ap.add_argument("--extra", default="", help="'key=value ...' for slam-ann-selfcal")
    ap.add_argument("--share", type=float, default=0.8, help="the acceptance share")
    ap.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="another run's --root: pair this run's self-calibrated trials with its",
    )
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--publish", action="store_true", help="copy results into benchmarks/")
    args = ap.parse_args()
    for tool in ("slam-ann-simulate", "slam-ann-selfcal", "slam-ann-evaluate"):
        if shutil.which(tool) is None and not Path(sys.executable).with_name(tool).is_file():
            raise SystemExit(f"error: {tool} not found: install slam-ann (pip install -e .)")
    t0 = time.perf_counter()
    steps = Steps(args.force)
    rows = []
    for s in args.buildings:
        world = ["world=generated", f"world.seed={s}"]
        truth = f"generated:{s}"
        if all(args.size):
            length, width = args.size
            world.append(f"world.size=[{length:g},{width:g}]")
            truth += f":{length:g}x{width:g}"
        for gain in args.gains:
            g = args.root / f"gen{s}" / f"gain_{gain:g}"
            tag = f"gen{s}/g{gain:g}"
            sens = sensor_args(gain, s)
            models = {
                "wall": wall_corrector(steps, g, sens, tag),
                "self": self_corrector(
                    steps, g, sens, tag, world, args.selfcal_seed, options=args.extra.split()
                ),
            }
            report = evaluate_drive(steps, g, tag, world, truth, sens, models, args.trials)
            selfcal = json.loads((g / "selfcal" / "report.json").read_text())
            base = None
            if args.baseline is not None:
                b = args.baseline / g.relative_to(args.root) / "eval" / "report.json"
                if not b.is_file():
                    raise SystemExit(f"error: --baseline: missing {b}")
                base = json.loads(b.read_text())
            rows.append(
                {
                    "building": s,
                    "gain": gain,
                    **summarise(report, base),
                    "selfcal_stopped": selfcal.get("stopped"),
                }
            )
    out = {
        "benchmark": "selfcal_buildings",
        "trials": args.trials,
        "size_m": args.size if all(args.size) else None,
        "selfcal_extra": args.extra,
        "baseline": None if args.baseline is None else str(args.baseline),
        "rows": rows,
        "checks": checks(rows, args.share),
        **({"vs_baseline": vs_baseline(rows)} if args.baseline is not None else {}),
        "step_wall_s": steps.times,
        "wall_s": time.perf_counter() - t0,
    }
    args.root.mkdir(parents=True, exist_ok=True)
    files = {
        "json": args.root / "selfcal_buildings.json",
        "md": args.root / "selfcal_buildings.md",
        "png": args.root / "selfcal_buildings.png",
    }
    files["json"].write_text(json.dumps(out, indent=1) + "\n")
    files["md"].write_text(table(rows))
    plot(rows, files["png"])
    if args.publish:
        shutil.copy(files["json"], HERE / "results" / files["json"].name)
        shutil.copy(files["md"], HERE / "results" / files["md"].name)
        shutil.copy(files["png"], HERE / "figures" / files["png"].name)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
