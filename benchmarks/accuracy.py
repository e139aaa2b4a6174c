"""Accuracy suite: inputs x seeds as ``slam-ann-slam`` runs, divergences first; JSON and a table.

    python benchmarks/accuracy.py                            # full suite, this checkout
    python benchmarks/accuracy.py --quick                    # the quick subset
    python benchmarks/accuracy.py --against 86bd587          # paired with a git revision
    python benchmarks/accuracy.py --against "slam.count=beam slam.ogain=1"   # paired with options
    python benchmarks/accuracy.py --against "slam.ogain=1" --with "slam.ogain=2"  # two option sets
    python benchmarks/accuracy.py --inputs gen3 csail_offset0 --seeds 10 --work runs/acc

Inputs (``INPUTS``; a missing shared file is reported as skipped with its path):

- ``gen<s>``: building ``s`` of the generated family (``world=generated world.seed=<s>``),
  driven along its default route (every corridor, so every loop), LDS-01 unit ``s`` at bias gain
  1, or Gazebo's laser on ``GAZEBO_SEEDS``; ``slam=lds01``. Truth: the simulator's poses and map.
- ``corridor_loop``, ``turtlebot3_world``, ``turtlebot3_house``: the built-in worlds, LDS-01
  unit 0, their default routes; ``slam=lds01``.
- ``csail`` (lag estimation ``auto``) and ``csail_offset0`` (``time_offset: 0.0``, as GMapping
  reads the log): ``../shared/datasets/mit-csail.clf.gz``, ``slam=gmapping_carmen``; truth: the
  reference poses.
- ``intel_noisy`` and ``intel_harsh``: the Intel log with synthesised raw odometry
  (``parity.noisy_intel``: today's noise, and about twice the noise with a larger scale error),
  ``slam=gmapping_carmen``; truth: the corrected poses.

Every build runs each group of inputs that share options as one multirun,
``slam-ann-slam -m input=a,b,... trials=K seed=S hydra/launcher=joblib`` (two jobs at a time, one
thread each); its K trials are seeds S..S+K-1. An input whose mean ATE is uncertain after the
first seeds (bootstrap interval half-width above ``WIDE_CI`` of the mean, or any divergence) gets
as many seeds again. Divergence: ``slam_ann.eval.divergence.DivergenceRule``.

Paired mode (``--against``): the same inputs and seeds run on both builds, A the baseline that
``--against`` names and B this checkout; per input, the paired mean difference of ATE (B - A)
with its bootstrap interval and the exact sign-flip p-value (Holm over inputs), and diverged
trials compared by McNemar's exact test, per input and pooled. The verdict applies the keep rule
(``slam_ann.eval.paired.keep_rule``). A git revision runs from a worktree of this repository
with this checkout's interpreter (its own ``slam_ann`` and configs first on the path).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from parity import CSAIL, CSAIL_REFERENCE, INTEL, INTEL_NOISE, INTEL_NOISE_HARSH, noisy_intel  # noqa: E402

GENERATED_SEEDS = tuple(range(12))
GAZEBO_SEEDS = (2, 6, 10)  # Gazebo's ideal laser on a quarter of the buildings
BUILTIN = ("corridor_loop", "turtlebot3_world", "turtlebot3_house")
CARMEN = ("csail", "csail_offset0", "intel_noisy", "intel_harsh")
INPUTS = (*(f"gen{s}" for s in GENERATED_SEEDS), *BUILTIN, *CARMEN)
QUICK = ("gen3", "gen11", "gen2", "turtlebot3_world", "csail_offset0", "intel_noisy")
SEEDS = 10
# An input gets a second set of seeds when its mean's 95 % interval is wider than this share of
# the mean either way, or when any trial diverged: the mean is then mostly whether one was drawn.
WIDE_CI = 0.25
JOBS = 2  # jobs at a time: the machine's two cores


@dataclass
class Input:
    """One suite input: what runs (``input``, ``preset``, ``extra`` overrides) and its truth."""

    name: str
    input: Path | None = None
    truth: Path | None = None
    gt_map: Path | None = None
    preset: str = "lds01"
    extra: tuple[str, ...] = ()
    interpolate: bool = False
    skipped: str | None = None

    @property
    def group(self) -> tuple:
        """Inputs with equal options run in one multirun."""
        return (self.preset, self.extra)


@dataclass
class Trial:
    """One trial's figures."""

    seed: int
    ate_m: float
    loop_applicable: bool
    loop_closed: bool
    loop_error_m: float | None
    loop_errors_m: list[float]
    occupied_mapscore: float | None
    diverged: bool = False


@dataclass
class Build:
    """What runs: this checkout (``revision`` None) or a git revision, with ``overrides``."""

    label: str
    revision: str | None = None
    overrides: tuple[str, ...] = ()
    pythonpath: Path | None = None
    multirun: bool = True
    trials: dict[str, list[Trial]] = field(default_factory=dict)


# -- inputs -----------------------------------------------------------------------------------


def simulate(args: list[str], folder: Path) -> None:
    """``slam-ann-simulate <args> out=<folder>`` unless ``folder`` already holds a finished run."""
    if (folder / "gt_trajectory.tum").is_file():
        return
    exe = Path(sys.executable).with_name("slam-ann-simulate")
    cmd = [str(exe), *args, "seed=0", f"out={folder}", "progress=false"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def prepare(name: str, work: Path) -> Input:
    """The ``Input`` called ``name``, its data made in ``work/inputs`` when needed."""
    folder = work / "inputs" / name
    if name.startswith("gen") or name in BUILTIN:
        if name.startswith("gen"):
            seed = int(name[3:])
            sensor = (
                ["sensor=gazebo"]
                if seed in GAZEBO_SEEDS
                else ["sensor=lds01", f"sensor.unit={seed}"]
            )
            world = ["world=generated", f"world.seed={seed}"]
        else:
            sensor, world = ["sensor=lds01"], [f"world={name}"]
        simulate([*world, *sensor], folder)
        return Input(
            name,
            folder / "bag",
            folder / "gt_trajectory.tum",
            folder / "gt_map.yaml",
            "lds01",
        )
    if name in ("csail", "csail_offset0"):
        if not CSAIL.is_file() or not CSAIL_REFERENCE.is_file():
            return Input(
                name, skipped=f"{CSAIL if not CSAIL.is_file() else CSAIL_REFERENCE} absent"
            )
        extra = () if name == "csail" else ("input_opts.time_offset=0.0",)
        return Input(name, CSAIL, CSAIL_REFERENCE, None, "gmapping_carmen", extra, True)
    if name in ("intel_noisy", "intel_harsh"):
        if not INTEL.is_file():
            return Input(name, skipped=f"{INTEL} absent")
        folder.mkdir(parents=True, exist_ok=True)
        log, truth = folder / "log.clf", folder / "truth.txt"
        if not log.is_file():
            noise = INTEL_NOISE if name == "intel_noisy" else INTEL_NOISE_HARSH
            noisy_intel(INTEL, log, truth, seed=0, noise=noise)
        extra = ("input_opts.carmen.out_of_order=drop",)
        return Input(name, log, truth, None, "gmapping_carmen", extra, True)
    raise SystemExit(f"error: --inputs: unknown input {name!r} (one of {', '.join(INPUTS)})")


# -- builds -----------------------------------------------------------------------------------


def parse_against(text: str, work: Path) -> Build:
    """``--against``: option overrides (any ``key=value``) or a git revision of this repository."""
    words = text.split()
    if any("=" in w for w in words):
        return Build("A", overrides=tuple(words))
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{text}^{{commit}}"],
        capture_output=True,
        text=True,
    )
    if rev.returncode != 0:
        raise SystemExit(
            f"error: --against: {text!r} is neither key=value overrides nor a revision"
        )
    sha = rev.stdout.strip()
    # Absolute: git runs in the repository (``-C``) and a link's target is read from the link's
    # folder, so a relative ``work`` would put the tree and the links in different places.
    work = work.resolve()
    tree = work / f"rev-{sha[:10]}"
    if not tree.is_dir():
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), sha],
            check=True,
            capture_output=True,
        )
    # The revision's packages under the names an installed slam-ann has (pyproject's mapping).
    shim = work / f"path-{sha[:10]}"
    shim.mkdir(exist_ok=True)
    for name, src in (("slam_ann", "slam_ann"), ("slam_ann_configs", "configs")):
        link = shim / name
        if link.is_symlink() and not link.exists():
            link.unlink()  # dangling: made from a relative ``work`` before it was resolved
        if not link.exists():
            link.symlink_to(tree / src)
    # Before slam-ann-slam's multirun jobs had folders of their own (its slam_app.yaml names the
    # sweep's subdir), every job wrote into one folder: such a revision runs one job per input.
    multirun = "subdir:" in (tree / "configs" / "slam_app.yaml").read_text()
    return Build("A", revision=sha, pythonpath=shim, multirun=multirun)


def slam_command(build: Build) -> tuple[list[str], dict]:
    """The command that runs ``slam-ann-slam`` of ``build``, and its environment."""
    env = dict(os.environ)
    if build.pythonpath is None:
        exe = Path(sys.executable).with_name("slam-ann-slam")
        return [str(exe)], env
    env["PYTHONPATH"] = str(build.pythonpath)
    # ``python -c`` puts the working folder first on sys.path: run from this checkout, it would
    # import the checkout's package in the revision's place.
    code = "import sys; sys.path[:] = [p for p in sys.path if p]; " + REVISION_MAIN
    return [sys.executable, "-c", code], env


#: What a revision build's interpreter runs (``slam_command``).
REVISION_MAIN = "from slam_ann.cli.slam import main; main()"


def run_group(build: Build, inputs: list[Input], seed: int, trials: int, folder: Path) -> dict:
    """One multirun of ``inputs`` (same options) on ``build``: seeds ``seed..seed+trials-1``.
    Returns ``{input name: job folder}``; finished jobs of an earlier call are reused."""
    done = _jobs(folder, inputs)
    if all(i.name in done and (done[i.name] / "slam.json").is_file() for i in inputs):
        return done
    cmd, env = slam_command(build)
    preset, extra = inputs[0].group
    common = [
        f"slam={preset}",
        f"trials={trials}",
        f"seed={seed}",
        "progress=false",
        "tensorboard=false",
        *extra,
        *build.overrides,
    ]
    if build.multirun:
        _run(
            [
                *cmd,
                "-m",
                "input=" + ",".join(str(i.input) for i in inputs),
                f"out={folder}",
                "hydra/launcher=joblib",
                f"hydra.launcher.n_jobs={min(JOBS, len(inputs))}",
                "hydra.sweep.subdir=job${hydra:job.num}",
                *common,
            ],
            env,
        )
        return _jobs(folder, inputs)
    # One process per input, JOBS at a time, one thread each (what the launcher would do); a
    # job's input is read back from its recorded overrides, as for a multirun.
    todo = [i for i in inputs if not (i.name in done and (done[i.name] / "slam.json").is_file())]
    taken = {int(p.name[3:]) for p in folder.glob("job*") if p.name[3:].isdigit()}
    free = (k for k in range(len(taken) + len(todo) + 1) if k not in taken)
    slots = [(next(free), i) for i in todo]

    def single(k: int, i: Input) -> None:
        job = [f"input={i.input}", f"out={folder}/job{k}", "threads=1"]
        _run([*cmd, *job, *common], env)

    with ThreadPoolExecutor(JOBS) as pool:
        list(pool.map(lambda ki: single(*ki), slots))
    return _jobs(folder, inputs)


def _run(cmd: list[str], env: dict) -> None:
    with tempfile.TemporaryFile("w+") as log:
        code = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env).returncode
        if code != 0:
            log.seek(0)
            raise RuntimeError(f"{' '.join(cmd[:4])} ... failed ({code}): {log.read()[-2000:]}")


def _jobs(folder: Path, inputs: list[Input]) -> dict:
    """``{input name: job folder}`` of a multirun folder, from each job's recorded overrides."""
    import yaml

    names = {str(i.input): i.name for i in inputs}
    out = {}
    for job in sorted(folder.glob("job*")) if folder.is_dir() else []:
        overrides = job / ".hydra" / "overrides.yaml"
        if not overrides.is_file():
            continue
        for o in yaml.safe_load(overrides.read_text()):
            name = names.get(o[len("input=") :]) if o.startswith("input=") else None
            # A finished job wins over one a killed run left behind.
            if name and not (name in out and (out[name] / "slam.json").is_file()):
                out[name] = job
    return out


# -- scoring ----------------------------------------------------------------------------------


def score_job(inp: Input, job: Path, seed: int, trials: int) -> list[Trial]:
    """Each trial's ATE, loop closure and occupied MapScore."""
    from slam_ann.eval.config import EvalConfig
    from slam_ann.eval.loop_closure import loop_closure
    from slam_ann.eval.trajectory_metrics import ate
    from slam_ann.eval.trial import evaluate_trial
    from slam_ann.io.map_server import read_map
    from slam_ann.io.reference import read_reference_trajectory
    from slam_ann.io.tum import read_tum

    cfg = EvalConfig()
    ref = (
        read_tum(inp.truth) if inp.truth.suffix == ".tum" else read_reference_trajectory(inp.truth)
    )
    truth_map = read_map(inp.gt_map) if inp.gt_map is not None else None
    out = []
    for k in range(trials):
        folder = job / f"trial_{k}" if trials > 1 else job
        est = read_tum(folder / "trajectory.tum")
        err = ate(est, ref, cfg.trajectory.max_dt, "se2", inp.interpolate).rmse
        lc = loop_closure(est, ref, cfg.loop_closure)
        occ = None
        if truth_map is not None:
            # Simulated odometry starts at the true start pose: the map is in the world frame.
            res = evaluate_trial(
                inp.name, folder / "map.yaml", truth_map, cfg, estimate_to_truth=(0, 0, 0)
            )
            occ = float(res.mapscore.occupied)
        loop_err = float(lc.max_trans_err) if lc.applicable else None
        errs = [float(e) for e in lc.trans_errors]
        out.append(Trial(seed + k, float(err), lc.applicable, lc.closed, loop_err, errs, occ))
    return out


def classify(trials_by_build: list[list[Trial]], rule) -> float:
    """Mark each trial diverged under ``rule``, with one ATE threshold over all builds' trials
    of the input; returns the threshold."""
    threshold = rule.ate_threshold([t.ate_m for ts in trials_by_build for t in ts])
    for ts in trials_by_build:
        for t in ts:
            t.diverged = rule.diverged(t.ate_m, t.loop_errors_m, threshold)
    return threshold


def needs_more_seeds(trials: list[Trial]) -> bool:
    """Is the input's mean too uncertain after its first seeds (``WIDE_CI``, or a divergence)?"""
    from slam_ann.eval.stats import bootstrap_mean_ci

    if any(t.diverged for t in trials):
        return True
    ci = bootstrap_mean_ci([t.ate_m for t in trials])
    return max(ci.high - ci.estimate, ci.estimate - ci.low) > WIDE_CI * abs(ci.estimate)


# -- statistics -------------------------------------------------------------------------------


def summarise(trials: list[Trial], threshold: float) -> dict:
    """Per-input figures of one build."""
    from slam_ann.eval.stats import bootstrap_mean_ci, wilson_interval

    ates = [t.ate_m for t in trials]
    div = sum(t.diverged for t in trials)
    applicable = [t for t in trials if t.loop_applicable]
    occ = [t.occupied_mapscore for t in trials if t.occupied_mapscore is not None]
    return {
        "trials": len(trials),
        "ate_median_m": statistics.median(ates),
        "ate_mean_m": bootstrap_mean_ci(ates).to_json(),
        "ate_min_m": min(ates),
        "ate_max_m": max(ates),
        "diverged": div,
        "divergence_rate": wilson_interval(div, len(trials)).to_json(),
        "ate_threshold_m": threshold,
        "loops_closed": sum(t.loop_closed for t in applicable),
        "loops_applicable": len(applicable),
        "occupied_mapscore_median": statistics.median(occ) if occ else None,
        "per_trial": [t.__dict__ for t in trials],
    }


def suite_summary(per_input: dict) -> dict:
    """Suite-wide figures of one build: the divergence rate over all trials, the median of the
    inputs' median ATEs."""
    from slam_ann.eval.stats import wilson_interval

    n = sum(s["trials"] for s in per_input.values())
    div = sum(s["diverged"] for s in per_input.values())
    return {
        "inputs": len(per_input),
        "trials": n,
        "diverged": div,
        "divergence_rate": wilson_interval(div, n).to_json(),
        "median_of_medians_ate_m": statistics.median(s["ate_median_m"] for s in per_input.values()),
    }


def outcomes(trials: list[Trial]):
    """The trials as ``slam_ann.eval.paired.Outcome``."""
    from slam_ann.eval.paired import Outcome

    return [Outcome(t.seed, t.ate_m, t.diverged) for t in trials]


# -- report -----------------------------------------------------------------------------------


BUILD_COLUMNS = [
    "input",
    "trials",
    "median ATE (m)",
    "mean ATE [95 % CI] (m)",
    "diverged [95 % CI]",
    "loops closed",
    "occupied MapScore",
]
PAIRED_COLUMNS = [
    "input",
    "pairs",
    "mean ATE diff [95 % CI] (m)",
    "p (sign-flip)",
    "significant (Holm)",
    "diverged A / B",
    "McNemar p",
]


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _ci(d: dict, digits: int = 3) -> str:
    return f"{d['estimate']:.{digits}f} [{d['low']:.{digits}f}, {d['high']:.{digits}f}]"


def markdown(report: dict) -> str:
    """The report as markdown tables."""
    lines = []
    paired = len(report["builds"]) == 2
    for label, build in report["builds"].items():
        head = f"Build {label}: {build['describe']}" if paired else build["describe"].capitalize()
        lines += [
            f"### {head}",
            "",
            _row(BUILD_COLUMNS),
            _row(["---"] * len(BUILD_COLUMNS)),
        ]
        for name, s in build["inputs"].items():
            occ = s["occupied_mapscore_median"]
            rate = s["divergence_rate"]
            lines.append(
                f"| {name} | {s['trials']} | {s['ate_median_m']:.3f} | {_ci(s['ate_mean_m'])} | "
                f"{s['diverged']} [{rate['low']:.2f}, {rate['high']:.2f}] | "
                f"{s['loops_closed']}/{s['loops_applicable']} | "
                f"{'' if occ is None else f'{occ:.3f}'} |"
            )
        su = build["suite"]
        r = su["divergence_rate"]
        lines += [
            "",
            f"Suite: {su['diverged']} of {su['trials']} trials diverged "
            f"({100 * r['estimate']:.1f} %, 95 % CI {100 * r['low']:.1f}-{100 * r['high']:.1f} %); "
            f"median of the inputs' median ATE {su['median_of_medians_ate_m']:.3f} m.",
            "",
        ]
    if "paired" in report:
        p = report["paired"]
        lines += [
            "### Paired: B - A on the same seeds",
            "",
            _row(PAIRED_COLUMNS),
            _row(["---"] * len(PAIRED_COLUMNS)),
        ]
        for name, s in p["inputs"].items():
            lines.append(
                f"| {name} | {s['pairs']} | {_ci(s['ate_diff_mean_m'])} | {s['ate_diff_p']:.4f} | "
                f"{'yes' if s.get('ate_diff_significant') else 'no'} | "
                f"{s['diverged_a']} / {s['diverged_b']} | {s['divergence_p']:.3f} |"
            )
        v = p["verdict"]
        lines += [
            "",
            f"Divergences: {v['diverged_only_a']} pairs diverged only on A, "
            f"{v['diverged_only_b']} only on B (McNemar p = {v['divergence_p']:.4f}). Inputs "
            f"significantly worse: {', '.join(v['inputs_worse']) or 'none'}; better: "
            f"{', '.join(v['inputs_better']) or 'none'}.",
            f"Keep rule: {'keep B' if v['keep_b'] else 'reject B'}"
            f"{' (B better)' if v['b_better'] else ''}.",
            "",
        ]
    lines.append(
        f"Run: {report['wall_s'] / 60:.1f} min wall on {os.cpu_count()} cores "
        f"({report['mode']} suite, {report['seeds']} seeds per input"
        f"{', more where needed' if report.get('extended', True) else ''})."
    )
    return "\n".join(lines) + "\n"


# -- main -------------------------------------------------------------------------------------


def group_folder(work: Path, build: Build, tag: str, members: list[Input]) -> Path:
    """Where a group's runs live: under the build (a revision, or ``here``) and a hash of what
    decides the results (the inputs, preset, options and, for this checkout, the code and the
    preset's values), so a later run reuses finished jobs only when nothing of that changed."""
    import hashlib
    import json

    preset, extra = members[0].group
    what = [preset, list(extra), sorted(m.name for m in members), list(build.overrides)]
    if build.revision is None:
        # This checkout: the filter's effective parameters stand for the preset and the slam.*
        # overrides, so the same values reached either way share their runs.
        import yaml

        from slam_ann.rbpf.presets import slam_config

        slam = {}
        rest = []
        for o in build.overrides:
            key, _, value = o.partition("=")
            if key.startswith("slam."):
                slam[key[len("slam.") :]] = yaml.safe_load(value)
            else:
                rest.append(o)
        what = [list(extra), sorted(m.name for m in members), rest]
        what += [code_version(), repr(slam_config(preset, **slam))]
    digest = hashlib.sha256(json.dumps(what).encode()).hexdigest()[:12]
    return work / "runs" / (build.revision[:10] if build.revision else "here") / f"{tag}-{digest}"


def code_version() -> str:
    """This checkout's library and input options as git trees, with a hash of any uncommitted
    change to them: what a change of the code or the input readers' defaults changes."""
    import hashlib

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True
        ).stdout.strip()

    paths = ["slam_ann", "configs/input_opts"]
    trees = [git("rev-parse", f"HEAD:{p}") for p in paths]
    diff = git("diff", "HEAD", "--", *paths)
    return "+".join(trees) + ("+" + hashlib.sha256(diff.encode()).hexdigest()[:12] if diff else "")


def describe(build: Build) -> str:
    """One line naming what a build runs."""
    what = "this checkout" if build.revision is None else f"revision {build.revision[:10]}"
    return what + (f" with {' '.join(build.overrides)}" if build.overrides else "")


def main() -> None:
    """Run the suite (and the paired build) and write JSON + markdown."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"the subset {', '.join(QUICK)}")
    ap.add_argument("--inputs", nargs="+", default=None, help="inputs to run (default: all)")
    ap.add_argument("--seeds", type=int, default=SEEDS, help="first seeds per input")
    ap.add_argument("--no-extend", action="store_true", help="never add a second set of seeds")
    ap.add_argument("--against", default=None, help="a git revision or 'key=value ...' overrides")
    ap.add_argument("--with", dest="with_", default="", help="'key=value ...' for this checkout")
    ap.add_argument("--work", type=Path, default=None, help="folder for inputs and runs (kept)")
    ap.add_argument("--out", type=Path, default=None, help="write <out>.json and <out>.md")
    args = ap.parse_args()
    from slam_ann.eval.divergence import DivergenceRule
    from slam_ann.jsonio import dumps, write_json

    t0 = time.perf_counter()
    work = (args.work or Path(tempfile.mkdtemp(prefix="slam-ann-accuracy-"))).resolve()
    work.mkdir(parents=True, exist_ok=True)
    names = args.inputs or list(QUICK if args.quick else INPUTS)
    rule = DivergenceRule()
    print(f"accuracy: preparing {len(names)} inputs in {work}", file=sys.stderr)
    # Two simulations at a time (each runs on one core); CARMEN inputs are cheap.
    with ThreadPoolExecutor(JOBS) as pool:
        inputs = list(pool.map(lambda n: prepare(n, work), names))
    skipped = {i.name: i.skipped for i in inputs if i.skipped}
    inputs = [i for i in inputs if not i.skipped]
    # Paired: A is the baseline named by --against, B this checkout (the change under test).
    mine = tuple(args.with_.split())
    builds = [Build("A", overrides=mine)]
    if args.against:
        builds = [parse_against(args.against, work), Build("B", overrides=mine)]

    def run_all(batch: list[Input], seed: int, trials: int, tag: str) -> None:
        groups: dict[tuple, list[Input]] = {}
        for i in batch:
            groups.setdefault(i.group, []).append(i)
        for build in builds:
            for key, members in groups.items():
                folder = group_folder(work, build, tag, members)
                who = ", ".join(m.name for m in members)
                print(
                    f"accuracy: build {build.label}, {tag}, {key[0]}: {who} x {trials} seeds "
                    f"from {seed}",
                    file=sys.stderr,
                )
                jobs = run_group(build, members, seed, trials, folder)
                for m in members:
                    build.trials.setdefault(m.name, []).extend(
                        score_job(m, jobs[m.name], seed, trials)
                    )

    run_all(inputs, 0, args.seeds, "seeds0")
    for i in inputs:
        classify([b.trials[i.name] for b in builds], rule)
    more = (
        []
        if args.no_extend
        else [i for i in inputs if any(needs_more_seeds(b.trials[i.name]) for b in builds)]
    )
    if more:
        run_all(more, args.seeds, args.seeds, f"seeds{args.seeds}")
    thresholds = {i.name: classify([b.trials[i.name] for b in builds], rule) for i in inputs}

    report = {
        "mode": "quick" if args.quick else ("custom" if args.inputs else "full"),
        "seeds": args.seeds,
        "extended": not args.no_extend,
        "divergence_rule": rule.to_json(),
        "skipped": skipped,
        "builds": {},
    }
    for b in builds:
        per_input = {i.name: summarise(b.trials[i.name], thresholds[i.name]) for i in inputs}
        report["builds"][b.label] = {
            "describe": describe(b),
            "revision": b.revision,
            "overrides": list(b.overrides),
            "inputs": per_input,
            "suite": suite_summary(per_input),
        }
    if len(builds) == 2:
        from slam_ann.eval.paired import keep_rule, paired_input

        a, b = builds
        per_input = {
            i.name: paired_input(outcomes(a.trials[i.name]), outcomes(b.trials[i.name]))
            for i in inputs
        }
        report["paired"] = {"inputs": per_input, "verdict": keep_rule(per_input)}
    report["wall_s"] = time.perf_counter() - t0
    text = markdown(report)
    print(text, file=sys.stderr)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out.with_suffix(".json"), report)
        args.out.with_suffix(".md").write_text(text)
    print(dumps(report))


if __name__ == "__main__":
    main()
