"""Whole-process CPU of ``slam-ann-slam`` on one input under several builds, in alternating runs.

    python benchmarks/cpu_compare.py --build base=2a97c3f --build here= \\
        --build search="slam.heading_search=0.4" --repeats 3

Each ``--build LABEL=SPEC`` is a git revision of this repository (run from a worktree through
``PYTHONPATH``, as ``benchmarks/accuracy.py --against`` does), optionally followed by
``key=value`` overrides (``--build base="2a97c3f backend=torch"``), or ``key=value`` overrides for
this checkout (empty: its defaults); among the overrides, ``env:NAME=VALUE`` sets an environment
variable of that build's process instead (e.g. ``env:MALLOC_MMAP_THRESHOLD_=4194304``).
Rounds alternate the builds (A, B, C, A, B, C, ...) so that a machine's drift lands on all of
them; every run is measured from outside (``os.wait4``: user + sys, wall, peak RSS of the
process alone). Prints JSON: every run, the medians, and each build's median CPU over the first
build's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _process import measure_process  # noqa: E402
from accuracy import CSAIL, ROOT, Build, parse_against, slam_command  # noqa: E402


def main() -> None:
    """Alternate the builds' runs and print the medians as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", action="append", required=True, help="LABEL=<revision|overrides>")
    ap.add_argument("--input", type=Path, default=CSAIL)
    ap.add_argument("--slam", default="gmapping_carmen", help="the slam preset")
    ap.add_argument("--extra", default="", help="'key=value ...' for every build")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "cpu_compare")
    args = ap.parse_args()
    from slam_ann.jsonio import dumps

    if not args.input.is_file():
        raise SystemExit(f"error: --input: {args.input} absent")
    args.work.mkdir(parents=True, exist_ok=True)
    builds = {}
    for spec in args.build:
        label, _, what = spec.partition("=")
        words = what.split()
        if words and "=" not in words[0]:  # a revision, then its overrides if any
            build = parse_against(words[0], args.work)
            builds[label] = replace(build, overrides=build.overrides + tuple(words[1:]))
        else:
            builds[label] = Build(label, overrides=tuple(what.split()))
    envs = {}  # label -> the env:NAME=VALUE words of its overrides, as a mapping
    for label, build in builds.items():
        envs[label] = dict(w[4:].split("=", 1) for w in build.overrides if w.startswith("env:"))
        words = tuple(w for w in build.overrides if not w.startswith("env:"))
        builds[label] = replace(build, overrides=words)
    runs: dict[str, list[dict]] = {label: [] for label in builds}
    for r in range(args.repeats):
        for label, build in builds.items():
            exe, env = slam_command(build)
            env = {**env, **envs[label]}
            with tempfile.TemporaryDirectory(dir=args.work) as out:
                cmd = [
                    *exe,
                    f"input={args.input}",
                    f"slam={args.slam}",
                    f"out={out}",
                    f"hydra.run.dir={out}/hydra",
                    "progress=false",
                    *args.extra.split(),
                    *build.overrides,
                ]
                with open(Path(out) / "stdout", "w") as so, open(Path(out) / "stderr", "w") as se:
                    code, usage = measure_process(cmd, so, se, env=env)
                err = (Path(out) / "stderr").read_text().strip().splitlines()[-1:] if code else []
            if code:  # a failed run's time measures the failure: no median is quoted
                why = " ".join(err)
                raise SystemExit(f"error: build {label}, round {r + 1}: exit {code}: {why}")
            runs[label].append({**usage, "rc": code})
            print(f"cpu_compare: round {r + 1}, {label}: {usage.get('cpu_s')}", file=sys.stderr)
    median = {
        label: {k: statistics.median(x[k] for x in rs) for k in ("cpu_s", "wall_s", "peak_rss_mib")}
        for label, rs in runs.items()
    }
    first = next(iter(median))
    ratio = {label: m["cpu_s"] / median[first]["cpu_s"] for label, m in median.items()}
    print(dumps({"input": str(args.input), "slam": args.slam, "builds": args.build,
                 "runs": runs, "median": median, "cpu_over_first": ratio}))  # fmt: skip


if __name__ == "__main__":
    main()
