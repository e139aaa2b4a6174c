"""Killed runs resume to the same report: ``slam-ann-pipeline`` and ``slam-ann-evaluate`` are
stopped at seeded moments by SIGINT, SIGTERM or SIGKILL (sent to the process group, as a shell's
Ctrl-C or a scheduler's kill), then the same command is run again to completion; its
``report.json`` and ``report.md`` must be the uninterrupted run's, bit for bit (the same input,
config and seed give the same maps: README), and what the killed run finished must be reused.

The moments are spread over the uninterrupted run's duration from when the app has started (its
Python imports take a third of this tiny run). After SIGINT or SIGTERM the last line on stderr is
the app's one interrupt line and the status is 130 or 143; a signal that still lands before the
app has installed its handlers (before Hydra wrote the run's config) gets Python's default
instead, and nothing has been written then.

The pipeline is ``test_pipeline.py``'s tiny configuration with one width and one trial per
condition; every cycle starts from an empty run folder at the same path as the reference run (the
report names its input by path). The evaluate cycles share one folder, each rerun writing over
what the previous cycle left. The default suite runs 3 pipeline kills; ``-m slow`` runs 10 and 3
evaluate kills.
"""

from __future__ import annotations

import functools
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from slam_ann.eval.verify import verify_report
from slam_ann.io.atomic import LEFTOVER
from slam_ann_training.pipeline import STAGES

BIN = Path(sys.executable).parent
ENV = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore"}
TINY = [
    "calibration.readings_per_distance=30",
    "widths=[2]",
    "train.optim.epochs=50",
    "world=turtlebot3_world",
    "duration_s=40",
    "trials=1",
    "slam.particles=5",
    "export.parity_readings=2000",
    "previews=false",
    "tensorboard=false",
    "progress=false",
]
EVALUATE = ["trials=1", "slam.particles=5", "previews=false", "tensorboard=false", "progress=false"]
REPORT = ("report.json", "report.md")
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}
PIPELINE_LINE = re.compile(
    r"error: slam-ann-pipeline interrupted by (?P<sig>SIG[A-Z]+)( during stage (?P<stage>\w+))?; "
    r"rerun the same command to resume \(finished stages are kept\)"
)
EVALUATE_LINE = re.compile(
    r"error: slam-ann-evaluate interrupted by (?P<sig>SIG[A-Z]+); rerun the same command to run "
    r"it again \(nothing half-written is kept\)"
)
TIMEOUT_S = 300


@dataclass
class Finished:
    """One process: exit status (negative: the signal that ended it), stderr, seconds, when it
    started (``time.time_ns``) and whether the signal was sent."""

    rc: int
    stderr: str
    wall_s: float
    start_ns: int
    signalled: bool = False


def _run(cmd: list[str], logs: Path, delay: float | None = None, sig: int | None = None):
    """Run ``cmd`` in a new process group; with ``delay``, send ``sig`` to the group then
    (unless it ended before)."""
    logs.mkdir(parents=True, exist_ok=True)
    with open(logs / "stdout", "w") as out, open(logs / "stderr", "w") as err:
        start_ns, t0 = time.time_ns(), time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=ENV, start_new_session=True)
        signalled = False
        if delay is not None:
            try:
                proc.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, sig)
                    signalled = True
                except ProcessLookupError:  # it ended just now
                    pass
        try:
            rc = proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
        wall = time.perf_counter() - t0
    return Finished(rc, (logs / "stderr").read_text(), wall, start_ns, signalled)


def schedule(seed: int, n: int, start_s: float, end_s: float) -> list[tuple[float, signal.Signals]]:
    """``n`` kill moments spread over ``start_s..end_s`` (one in each n-th, at a seeded place)
    and a seeded mix of SIGINT, SIGTERM and SIGKILL, each at least n // 3 times."""
    rng = random.Random(seed)
    kinds = [signal.SIGINT, signal.SIGTERM, signal.SIGKILL]
    sigs = (kinds * n)[:n]
    rng.shuffle(sigs)
    span = end_s - start_s
    return [(start_s + span * (i + rng.random()) / n, s) for i, s in enumerate(sigs)]


def _moments(seed: int, n: int, first: Finished, out: Path) -> list[tuple[float, signal.Signals]]:
    # Over the uninterrupted run's duration, from when the app had started (Hydra wrote its
    # config: Python's imports before that take a third of this tiny run) to 95 % of its end.
    started_s = ((out / ".hydra" / "config.yaml").stat().st_mtime_ns - first.start_ns) / 1e9
    return schedule(seed, n, max(0.0, started_s), 0.95 * first.wall_s)


def _reports(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in REPORT}


def _leftovers(out: Path) -> list[str]:
    return [str(p.relative_to(out)) for p in out.rglob(".*") if LEFTOVER.match(p.name)]


def _written_since(path: Path, start_ns: int) -> bool:
    return path.is_file() and path.stat().st_mtime_ns >= start_ns


def _where(killed: Finished, sig: int, out: Path, line: re.Pattern, last_file: str) -> str:
    """Check how the killed run ended; returns where the signal landed (a stage, when the
    interrupt line names one). ``last_file``: what the app writes last."""
    if killed.rc == 0 or not killed.signalled:
        assert killed.rc == 0, killed.stderr[-2000:]
        return "after the end"
    if sig == signal.SIGKILL:
        assert killed.rc == -signal.SIGKILL, killed.stderr[-2000:]
        return "SIGKILL"
    if killed.rc == -sig:
        # Python's default action: only before the app's handlers (Hydra had not written its
        # config yet) or after them (the work done, the interpreter shutting down).
        if not _written_since(out / ".hydra" / "config.yaml", killed.start_ns):
            return "before the start"
        assert _written_since(out / last_file, killed.start_ns), killed.stderr[-2000:]
        return "after the end"
    last = killed.stderr.rstrip("\n").rsplit("\n", 1)[-1]
    m = line.fullmatch(last)
    assert m and m["sig"] == signal.Signals(sig).name, killed.stderr[-2000:]
    assert killed.rc == STATUS[sig], killed.stderr[-2000:]
    return m.groupdict().get("stage") or "the app"


@dataclass
class Reference:
    """The uninterrupted pipeline run: its command, folder, report bytes, the run itself and
    the evaluate inputs it made."""

    cmd: list[str]
    out: Path
    reports: dict[str, bytes]
    moments: Callable[[int, int], list[tuple[float, signal.Signals]]]
    inputs: Path


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Reference:
    base = tmp_path_factory.mktemp("killed")
    out = base / "run"
    cmd = [str(BIN / "slam-ann-pipeline"), f"out={out}", *TINY]
    first = _run(cmd, base / "logs" / "reference")
    assert first.rc == 0, first.stderr[-3000:]
    assert verify_report(out) == []
    inputs = base / "inputs"  # for slam-ann-evaluate: the simulated bag and the corrector
    inputs.mkdir()
    shutil.copytree(out / "run" / "bag", inputs / "bag")
    shutil.copy(out / "model.onnx", inputs / "model.onnx")
    moments = functools.partial(_moments, first=first, out=out)
    return Reference(cmd, out, _reports(out), moments, inputs)


def _kill_and_resume(ref: Reference, seed: int, n: int) -> list[tuple[str, str]]:
    """``n`` pipeline cycles (kill at a seeded moment, then resume to the end), each from an
    empty folder; returns (signal, where it landed) per cycle."""
    landed = []
    for i, (delay, sig) in enumerate(ref.moments(seed, n)):
        shutil.rmtree(ref.out, ignore_errors=True)
        logs = ref.out.parent / "logs" / f"seed{seed}_{i}"
        killed = _run(ref.cmd, logs / "killed", delay, sig)
        where = _where(killed, sig, ref.out, PIPELINE_LINE, "pipeline.json")
        finished = [s for s in STAGES if (ref.out / "stages" / f"{s}.json").is_file()]
        if where == "SIGKILL":
            where = f"after {finished[-1]}" if finished else "before any stage ended"
        landed.append((sig.name, where))
        resumed = _run(ref.cmd, logs / "resumed")
        assert resumed.rc == 0, resumed.stderr[-3000:]
        assert _reports(ref.out) == ref.reports, f"cycle {i}: {sig.name} at {delay:.1f} s"
        assert _leftovers(ref.out) == []
        stages = json.loads((ref.out / "pipeline.json").read_text())["stages"]
        # What the killed run finished is reused, not recomputed.
        assert [s for s in finished if not stages[s]["skipped"]] == [], (finished, stages)
        assert verify_report(ref.out) == []
    return landed


def test_a_killed_pipeline_resumes_to_the_same_report(reference):
    landed = _kill_and_resume(reference, seed=0, n=3)
    print("kills landed:", landed)
    assert sum(where != "after the end" for _, where in landed) >= 2, landed


@pytest.mark.slow
def test_ten_killed_pipelines_and_three_killed_evaluations_resume_to_the_same_report(
    reference, tmp_path
):
    landed = _kill_and_resume(reference, seed=1, n=10)
    print("kills landed:", landed)
    assert sum(where != "after the end" for _, where in landed) >= 8, landed
    assert len({where for _, where in landed}) >= 3, landed  # spread over several stages

    out = tmp_path / "evaluate"
    inputs = reference.inputs
    cmd = [
        str(BIN / "slam-ann-evaluate"), f"input={inputs / 'bag'}", "gt=turtlebot3_world",
        f"corrector={inputs / 'model.onnx'}", f"out={out}", *EVALUATE,
    ]  # fmt: skip
    first = _run(cmd, tmp_path / "logs" / "reference")
    assert first.rc == 0, first.stderr[-3000:]
    expected = _reports(out)
    for i, (delay, sig) in enumerate(_moments(2, 3, first, out)):
        killed = _run(cmd, tmp_path / "logs" / f"{i}_killed", delay, sig)
        _where(killed, sig, out, EVALUATE_LINE, "evaluate.json")
        t0 = time.time_ns()
        again = _run(cmd, tmp_path / "logs" / f"{i}_again")
        assert again.rc == 0, again.stderr[-3000:]
        assert (out / "report.json").stat().st_mtime_ns >= t0  # written by this run
        assert _reports(out) == expected, f"evaluate cycle {i}: {sig.name} at {delay:.1f} s"
        assert verify_report(out) == []
