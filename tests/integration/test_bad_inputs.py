"""The bad-input corpus: every console app given what a hostile new user gives it.

Every case is made at test time from small valid inputs (a 6-scan log written as ROS 2 / ROS 1
bags and a CARMEN log, a tiny exported corrector and its checkpoint, a calibration table, a
map), then broken: truncated, emptied, garbled, or given the wrong shape, type or place. Each
case runs the app's console entry point in this process (Hydra and torch are imported once,
which keeps ~90 cases to seconds) and asserts: exit status 1, exactly one ``error:`` line on
stderr that names the culprit, no traceback anywhere, and nothing left in ``out=`` beyond what
Hydra writes before the task (``.hydra/`` and the job log). A few cases run the real console
scripts in a subprocess, to prove the installed entry points behave the same.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import logging
import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from slam_ann.geometry import wrap_angle
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.map_server import write_map
from slam_ann.io.rosbag import BagTopics, write_bag
from slam_ann.sensor.corrector import CorrectorInfo, RangeCorrector, save_corrector
from slam_ann_export.onnx_export import export_corrector

B = 90  # beams per scan: small, so every reader and writer is quick
T = 6  # scans


# ---------------------------------------------------------------------------------------------
# Valid inputs, made once


def _log(ranges: np.ndarray | None = None) -> ScanLog:
    rng = np.random.default_rng(0)
    r = rng.uniform(0.3, 3.0, (T, B)).astype(np.float32) if ranges is None else ranges
    odom = np.cumsum(np.full((T, 3), [0.05, 0.0, 0.01]), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2])
    laser = LaserInfo(range_min=0.12, range_max=3.5, scan_time=0.2, profile="lds01")
    angles = np.deg2rad(np.arange(B, dtype=float) * 4.0)
    return ScanLog(1.7e9 + 0.2 * np.arange(T), r, angles, odom, laser)


def _carmen_lines(n_beams=(B,) * T, values=None) -> list[str]:
    lines = []
    for t, n in enumerate(n_beams):
        r = values if values is not None else " ".join(["1.50"] * n)
        stamp = 100.0 + 0.2 * t
        lines.append(
            f"FLASER {n} {r} {0.05 * t:.2f} 0.0 0.0 {0.05 * t:.2f} 0.0 0.0 {stamp:.3f} host "
            f"{stamp:.3f}"
        )
    return lines


def _corrector() -> RangeCorrector:
    g = torch.Generator().manual_seed(1)
    m = RangeCorrector(
        4,
        info=CorrectorInfo(
            hidden=4, profile="lds01", range_min=0.12, range_max=3.5, train_mse=1e-4, test_mse=1e-4
        ),
    )
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 1e-3)
        m.set_normalisation(torch.tensor([[0.2], [3.4]]), torch.tensor([0.2, 3.4]))
    return m


class _Evil:
    # Unpickling calls os.system: a loader that executes pickles would create the marker file.
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@dataclass(frozen=True)
class Inputs:
    """Paths of the valid inputs (and a few broken ones that need care to make)."""

    root: Path
    ros2: Path  # bag folder, sqlite3
    mcap: Path  # bag folder, mcap
    ros1: Path  # .bag
    clf: Path
    onnx: Path
    ckpt: Path
    csv: Path
    map_yaml: Path
    pickle_marker: Path

    def path(self, name: str) -> Path:
        """A fresh path under the corpus folder."""
        return self.root / name

    def write(self, name: str, data: bytes | str) -> Path:
        """A file with ``data`` (bytes, or text) under the corpus folder."""
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            p.write_bytes(data)
        else:
            p.write_text(data)
        return p

    def storage(self, bag: Path) -> Path:
        """The single storage file inside a ROS 2 bag folder."""
        return next(f for f in bag.iterdir() if f.suffix in (".db3", ".mcap"))

    def copy_bag(self, name: str, src: Path | None = None) -> Path:
        """A copy of a ROS 2 bag folder (to break without touching the original)."""
        import shutil

        dst = self.root / name
        shutil.copytree(src or self.ros2, dst)
        return dst


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Inputs:
    root = tmp_path_factory.mktemp("corpus")
    log = _log()
    ros2 = write_bag(root / "ros2", log)
    mcap = write_bag(root / "mcap", log, storage="mcap")
    ros1 = write_bag(root / "run.bag", log, fmt="ros1")
    clf = root / "log.clf"
    clf.write_text("\n".join(_carmen_lines()) + "\n")
    model = _corrector()
    onnx = export_corrector(model, root / "model.onnx", parity_readings=1000).path
    ckpt = save_corrector(model, root / "model.ckpt")
    csv = root / "cal.csv"
    d = np.repeat(np.arange(0.2, 3.01, 0.2), 20)
    rng = np.random.default_rng(0)
    rows = [f"{x:.3f},{x + rng.normal(0, 0.01):.4f}" for x in d]
    csv.write_text("true_distance,reading\n" + "\n".join(rows) + "\n")
    occ = np.zeros((40, 40))
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 1.0
    grid = GridSpec(-1.0, -1.0, 0.05, 40, 40)
    map_yaml = write_map(OccupancyMap(occ, grid), root / "map.yaml")
    marker = root / "pickle_ran"
    return Inputs(root, ros2, mcap, ros1, clf, onnx, ckpt, csv, map_yaml, marker)


# ---------------------------------------------------------------------------------------------
# Running an app in this process


def _entry(app: str) -> Callable[[], None]:
    import importlib

    module, _, name = {
        "slam": "slam_ann.cli.slam:main",
        "simulate": "slam_ann.cli.simulate:main",
        "calibrate": "slam_ann.cli.calibrate:main",
        "train": "slam_ann_training.train:main",
        "export": "slam_ann_export.cli:main",
        "correct-bag": "slam_ann.cli.correct_bag:main",
        "evaluate": "slam_ann.cli.evaluate:main",
        "groundtruth": "slam_ann.cli.groundtruth:main",
        "pipeline": "slam_ann_training.pipeline:main",
        "evaluate-summary": "slam_ann.cli.evaluate_summary:main",
        "sweep-summary": "slam_ann_training.sweep_summary:main",
    }[app].partition(":")
    return getattr(importlib.import_module(module), name)


@contextlib.contextmanager
def _restored_logging():
    # Hydra configures the root logger for each job (console + file handlers); give the rest of
    # the test session its logging back, and close the job log files.
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        yield
    finally:
        for h in root.handlers:
            if h not in handlers:
                h.close()
        root.handlers[:] = handlers
        root.setLevel(level)


def run_app(app: str, args: list[str], cwd: Path) -> tuple[int, str, str]:
    """Run console app ``app`` with ``args`` in this process; returns (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    argv, old_cwd = sys.argv, os.getcwd()
    sys.argv = [f"slam-ann-{app}", *args]
    os.chdir(cwd)
    code = 0
    try:
        with (
            _restored_logging(),
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
        ):
            try:
                if app.endswith("summary"):
                    code = _entry(app)(args)
                else:
                    _entry(app)()
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else 1
    finally:
        sys.argv = argv
        os.chdir(old_cwd)
    return code, out.getvalue(), err.getvalue()


#: What Hydra writes into a run folder before the task starts (and may leave on failure).
HYDRA_FILES = {".hydra"}


def leftovers(folder: Path) -> list[str]:
    """What is in ``folder`` beyond Hydra's own files (``.hydra/``, ``<job>.log``)."""
    if not folder.exists():
        return []
    return sorted(
        p.name for p in folder.iterdir() if p.name not in HYDRA_FILES and p.suffix != ".log"
    )


def check_failure(code: int, stdout: str, stderr: str, culprits: tuple[str, ...]) -> str:
    """Assert the one-line failure contract; returns the error line."""
    assert "Traceback" not in stdout + stderr, stderr[-3000:]
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, f"want one error line, got {errors}: {stderr[-2000:]}"
    line = errors[0]
    for c in culprits:
        assert c in line, f"{c!r} not named in {line!r}"
    others = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("error:")]
    assert not others, f"stderr holds more than the error line: {others}"
    assert code == 1, f"exit status {code}: {line}"
    return line


# ---------------------------------------------------------------------------------------------
# Ways to break an input


def _truncated(i: Inputs, src: Path, name: str, keep: float = 0.5) -> Path:
    data = src.read_bytes()
    return i.write(name, data[: int(len(data) * keep)])


def _garbled(i: Inputs, src: Path, name: str) -> Path:
    # Same size, the middle half overwritten: headers intact, contents nonsense.
    data = bytearray(src.read_bytes())
    n = len(data)
    data[n // 4 : 3 * n // 4] = np.random.default_rng(0).bytes(3 * n // 4 - n // 4)
    return i.write(name, bytes(data))


def _bag_with_storage(i: Inputs, name: str, src: Path, make: Callable[[bytes], bytes]) -> Path:
    bag = i.copy_bag(name, src)
    f = i.storage(bag)
    f.write_bytes(make(f.read_bytes()))
    return bag


def _edit_scans(i: Inputs, name: str, edit: Callable[[int, object], object | bytes]) -> Path:
    """A copy of the sqlite3 bag whose /scan messages are replaced by ``edit(k, msg)`` (a
    message, re-serialised, or raw bytes)."""
    import sqlite3

    from slam_ann.io.rosbag import SCAN_TYPE, typestore_for

    bag = i.copy_bag(name)
    store = typestore_for("ros2")
    con = sqlite3.connect(i.storage(bag))
    (topic_id,) = con.execute("SELECT id FROM topics WHERE name = '/scan'").fetchone()
    rows = con.execute(
        "SELECT id, data FROM messages WHERE topic_id = ? ORDER BY timestamp", (topic_id,)
    ).fetchall()
    for k, (row, data) in enumerate(rows):
        new = edit(k, store.deserialize_cdr(data, SCAN_TYPE))
        if not isinstance(new, bytes):
            new = store.serialize_cdr(new, SCAN_TYPE)
        con.execute("UPDATE messages SET data = ? WHERE id = ?", (new, row))
    con.commit()
    con.close()
    return bag


def _with_metadata(i: Inputs, name: str, text: str) -> Path:
    bag = i.copy_bag(name)
    (bag / "metadata.yaml").write_text(text)
    return bag


def _scan_ranges(value: float, beam: int = 3):
    import dataclasses

    def edit(k, msg):
        r = np.array(msg.ranges, dtype=np.float32)
        r[beam] = value
        return dataclasses.replace(msg, ranges=r)

    return edit


def _scan_beams(k_changed: int = 2):
    import dataclasses

    def edit(k, msg):
        if k != k_changed:
            return msg
        r = np.append(np.array(msg.ranges, dtype=np.float32), np.float32(1.0))
        return dataclasses.replace(msg, ranges=r, intensities=np.zeros(0, np.float32))

    return edit


def _onnx_wrong_shape(i: Inputs) -> Path:
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("ranges", TensorProto.FLOAT, [None, 3])
    y = helper.make_tensor_value_info("corrected", TensorProto.FLOAT, [None, 3])
    graph = helper.make_graph(
        [helper.make_node("Identity", ["ranges"], ["corrected"])], "g", [x], [y]
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    path = i.path("wrong_shape.onnx")
    onnx.save(model, path)
    return path


def _evil_pickle(i: Inputs, name: str) -> Path:
    return i.write(name, pickle.dumps({"range_corrector": _Evil(i.pickle_marker)}, protocol=2))


# Folders made unwritable for root, who writes anywhere whatever the mode bits say: every
# write into them fails as the kernel fails it for anyone else (EACCES), see ``_deny_writes``.
DENIED: set[Path] = set()


def _unwritable(i: Inputs) -> Path:
    """A folder this process cannot write into: a ``chmod 500`` folder, or for root one whose
    writes ``_deny_writes`` refuses (no absolute system path, so any checkout runs it)."""
    d = i.path("readonly")
    d.mkdir(exist_ok=True)
    if os.geteuid() != 0:
        d.chmod(0o500)
    else:
        DENIED.add(d.resolve())
    return d


@pytest.fixture(autouse=True)
def _deny_writes(monkeypatch):
    """For root: creating a file or folder inside a ``DENIED`` folder raises EACCES, as a
    ``chmod 500`` folder does for any other user (the apps probe with ``tempfile.mkstemp`` and
    create with ``os.mkdir``/``os.makedirs``)."""
    if os.geteuid() != 0:
        yield
        return
    real_mkstemp, real_mkdir = tempfile.mkstemp, os.mkdir

    def denied(path) -> bool:
        p = Path(path).absolute()
        return any(p == d or d in p.parents for d in DENIED)

    def mkstemp(*args, dir=None, **kwargs):  # noqa: A002 - tempfile's own name
        if dir is not None and denied(Path(dir) / "x"):
            raise PermissionError(13, "Permission denied", str(dir))
        return real_mkstemp(*args, dir=dir, **kwargs)

    def mkdir(path, *args, **kwargs):
        if denied(path):
            raise PermissionError(13, "Permission denied", str(path))
        return real_mkdir(path, *args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(os, "mkdir", mkdir)
    yield


# ---------------------------------------------------------------------------------------------
# The corpus: (id, app, make) where make(inputs, work folder) -> (args, what the line must name)


@dataclass(frozen=True)
class Case:
    """One bad input: ``make(inputs, work)`` gives the app's arguments and the strings its error
    line must contain (the culprit: a file, a key, a value)."""

    id: str
    app: str
    make: Callable[[Inputs, Path], tuple[list[str], tuple[str, ...]]]


def _slam(input_: str | Path, *extra: str):
    return ["input=" + str(input_), "progress=false", "tensorboard=false", *extra]


def _slam_case(id_: str, make_input, *names: str, extra: tuple[str, ...] = ()) -> Case:
    # A slam-ann-slam run on a broken input; the line must name that input (and ``names``).
    def make(i: Inputs, w: Path):
        path = make_input(i)
        return [*_slam(path, *extra), f"out={w / 'out'}"], (path.name, *names)

    return Case(id_, "slam", make)


def _ovr(app: str, id_: str, args: list[str], *names: str) -> Case:
    # An override that must fail at compose or validation time, before any work.
    def make(i: Inputs, w: Path):
        return [*args, f"out={w / 'out'}"], names

    return Case(id_, app, make)


FLASER = _carmen_lines()
CASES = [
    # -- ROS 2 bags (sqlite3, mcap), ROS 1 bags: missing, empty, cut short, garbled
    _slam_case("ros2-missing", lambda i: i.path("nosuch_bag"), "not found"),
    _slam_case("db3-zero-bytes", lambda i: i.write("empty.db3", b"")),
    _slam_case("db3-truncated", lambda i: _truncated(i, i.storage(i.ros2), "cut.db3")),
    _slam_case("db3-garbled", lambda i: _garbled(i, i.storage(i.ros2), "garbled.db3")),
    _slam_case("mcap-zero-bytes", lambda i: i.write("empty.mcap", b"")),
    _slam_case("mcap-truncated", lambda i: _truncated(i, i.storage(i.mcap), "cut.mcap")),
    _slam_case("mcap-garbled", lambda i: _garbled(i, i.storage(i.mcap), "garbled.mcap")),
    _slam_case(
        "ros2-folder-truncated-db3",
        lambda i: _bag_with_storage(i, "bag_cut", i.ros2, lambda b: b[: len(b) // 2]),
    ),
    _slam_case(
        "ros2-folder-garbled-mcap",
        lambda i: _bag_with_storage(
            i, "bag_garbled_mcap", i.mcap, lambda b: b[:8] + b"\0" * (len(b) - 16) + b[-8:]
        ),
    ),
    _slam_case(
        "ros2-folder-no-metadata", lambda i: i.write("nometa/x.txt", "x").parent, "metadata.yaml"
    ),
    _slam_case(
        "ros2-metadata-garbled",
        lambda i: _with_metadata(i, "bag_meta_garbled", ":\n  - [unclosed"),
    ),
    _slam_case(
        "ros2-metadata-not-a-bag",
        lambda i: _with_metadata(i, "bag_meta_list", "[1, 2, 3]\n"),
    ),
    _slam_case("ros1-zero-bytes", lambda i: i.write("empty.bag", b"")),
    _slam_case("ros1-truncated", lambda i: _truncated(i, i.ros1, "cut.bag")),
    _slam_case("ros1-garbled", lambda i: _garbled(i, i.ros1, "garbled.bag")),
    _slam_case("ros1-not-a-bag", lambda i: i.write("text.bag", "hello, I am not a bag\n")),
    # -- topics and scan contents
    _slam_case(
        "bag-without-scan-topic",
        lambda i: write_bag(i.path("noscan"), _log(), topics=BagTopics(scan="/other_scan")),
        "/scan",
    ),
    _slam_case(
        "bag-without-odom-topic",
        lambda i: write_bag(i.path("noodom"), _log(), topics=BagTopics(odom="/other_odom")),
        "/odom",
    ),
    _slam_case("bag-scan-nan", lambda i: _edit_scans(i, "scan_nan", _scan_ranges(np.nan))),
    _slam_case("bag-scan-negative", lambda i: _edit_scans(i, "scan_neg", _scan_ranges(-2.0))),
    _slam_case("bag-scan-minus-inf", lambda i: _edit_scans(i, "scan_minf", _scan_ranges(-np.inf))),
    _slam_case("bag-beam-count-changes", lambda i: _edit_scans(i, "scan_beams", _scan_beams())),
    _slam_case(
        "bag-scan-undecodable", lambda i: _edit_scans(i, "scan_junk", lambda k, m: b"\x00\x01")
    ),
    # -- CARMEN logs
    _slam_case("clf-empty", lambda i: i.write("empty.clf", "")),
    _slam_case("clf-comments-only", lambda i: i.write("comments.clf", "# a log\n# nothing\n")),
    _slam_case(
        "clf-truncated-line",
        lambda i: i.write("cut.clf", "\n".join(FLASER[:3] + [FLASER[3][: len(FLASER[3]) // 2]])),
        "line 4",
    ),
    _slam_case(
        "clf-bad-count",
        lambda i: i.write("count.clf", "\n".join([FLASER[0].replace(f"FLASER {B} ", "FLASER x ")])),
        "line 1",
    ),
    _slam_case(
        "clf-count-too-big",
        lambda i: i.write("count_big.clf", FLASER[0].replace(f"FLASER {B} ", "FLASER 100000 ")),
        "line 1",
    ),
    _slam_case(
        "clf-negative-count",
        lambda i: i.write("count_neg.clf", FLASER[0].replace(f"FLASER {B} ", "FLASER -5 ")),
        "line 1",
    ),
    _slam_case(
        "clf-bad-timestamp",
        lambda i: i.write(
            "stamp.clf", "\n".join(FLASER[:2] + [FLASER[2].replace("100.400 host", "abc host")])
        ),
        "line 3",
    ),
    _slam_case(
        "clf-nan-reading",
        lambda i: i.write("nan.clf", "\n".join(_carmen_lines(values=" ".join(["nan"] * B)))),
        "line 1",
    ),
    _slam_case(
        "clf-negative-reading",
        lambda i: i.write("neg.clf", "\n".join(_carmen_lines(values=" ".join(["-1.0"] * B)))),
        "line 1",
    ),
    _slam_case(
        "clf-inf-reading",
        lambda i: i.write("inf.clf", "\n".join(_carmen_lines(values=" ".join(["inf"] * B)))),
        "line 1",
    ),
    _slam_case(
        "clf-beam-count-changes",
        lambda i: i.write("beams.clf", "\n".join(_carmen_lines(n_beams=(B, B, B + 1, B, B, B)))),
        "line 3",
    ),
    _slam_case("clf-binary", lambda i: i.write("binary.clf", np.random.default_rng(1).bytes(4000))),
    _slam_case("gz-not-gzip", lambda i: i.write("plain.clf.gz", "\n".join(FLASER))),
    _slam_case(
        "gz-truncated",
        lambda i: i.write("cut.clf.gz", gzip.compress("\n".join(FLASER).encode())[:-30]),
    ),
    _slam_case("gz-zero-bytes", lambda i: i.write("empty.clf.gz", b"")),
    _slam_case("input-unknown-kind", lambda i: i.write("notes.txt", "hello\n")),
    # -- correctors given to slam
    Case(
        "corrector-missing",
        "slam",
        lambda i, w: (
            [*_slam(i.clf), "corrector=nosuch.onnx", f"out={w / 'out'}"],
            ("nosuch.onnx", "not found"),
        ),
    ),
    Case(
        "corrector-junk-onnx",
        "slam",
        lambda i, w: (
            [
                *_slam(i.clf),
                f"corrector={i.write('junk.onnx', b'not a model' * 10)}",
                f"out={w / 'out'}",
            ],
            ("junk.onnx",),
        ),
    ),
    Case(
        "corrector-empty-onnx",
        "slam",
        lambda i, w: (
            [*_slam(i.clf), f"corrector={i.write('empty.onnx', b'')}", f"out={w / 'out'}"],
            ("empty.onnx",),
        ),
    ),
    Case(
        "corrector-wrong-shape-onnx",
        "slam",
        lambda i, w: (
            [*_slam(i.clf), f"corrector={_onnx_wrong_shape(i)}", f"out={w / 'out'}"],
            ("wrong_shape.onnx",),
        ),
    ),
    Case(
        "corrector-junk-ckpt",
        "slam",
        lambda i, w: (
            [
                *_slam(i.clf),
                f"corrector={i.write('junk.ckpt', b'PK junk' * 20)}",
                f"out={w / 'out'}",
            ],
            ("junk.ckpt",),
        ),
    ),
    Case(
        "corrector-pickle-ckpt",
        "slam",
        lambda i, w: (
            [*_slam(i.clf), f"corrector={_evil_pickle(i, 'evil.ckpt')}", f"out={w / 'out'}"],
            ("evil.ckpt",),
        ),
    ),
    # -- overrides and config values
    _ovr(
        "slam", "override-wrong-type", _slam("x.clf", "slam.particles=abc"), "slam.particles", "abc"
    ),
    _ovr("slam", "override-float-for-int", _slam("x.clf", "seed=1.5"), "seed", "1.5"),
    _ovr("slam", "override-unknown-key", _slam("x.clf", "slam.nosuch=1"), "slam.nosuch"),
    _ovr("slam", "override-unknown-top-key", _slam("x.clf", "nosuch=1"), "nosuch"),
    _ovr(
        "slam",
        "override-unknown-group-option",
        _slam("x.clf", "slam=nosuch"),
        "slam",
        "nosuch",
        "gmapping",
    ),
    _ovr("slam", "override-unparsable", _slam("x.clf", "slam.particles=[1"), "slam.particles=[1"),
    _ovr("slam", "override-append-existing", _slam("x.clf", "+slam.particles=3"), "slam.particles"),
    _ovr("slam", "override-bad-value", _slam("x.clf", "trials=0"), "trials", "0"),
    _ovr("slam", "override-bad-threads", _slam("x.clf", "threads=-1"), "threads"),
    _ovr("slam", "override-bad-trial-batch", _slam("x.clf", "trial_batch=0"), "trial_batch", "0"),
    _ovr(
        "slam",
        "override-bad-batch-pool",
        _slam("x.clf", "batch_pool_mib=-5"),
        "batch_pool_mib",
        "-5",
    ),
    _ovr("slam", "input-not-given", ["progress=false"], "input"),
    _ovr("simulate", "simulate-unknown-sensor", ["sensor=nosuch"], "sensor", "nosuch", "lds01"),
    _ovr(
        "simulate", "simulate-unknown-world", ["world=nosuch"], "world", "nosuch", "corridor_loop"
    ),
    _ovr("simulate", "simulate-negative-duration", ["duration_s=-1"], "duration_s", "-1"),
    _ovr("simulate", "simulate-bad-bag-format", ["bag_format=ros3"], "bag_format", "ros3"),
    _ovr(
        "simulate", "simulate-device-nosuch", ["device=nosuch", "duration_s=1"], "device", "nosuch"
    ),
    _ovr("calibrate", "calibrate-unknown-sensor", ["sensor=nosuch"], "sensor", "nosuch"),
    _ovr(
        "calibrate",
        "calibrate-wrong-type",
        ["calibration.readings_per_distance=abc"],
        "calibration.readings_per_distance",
        "abc",
    ),
    _ovr("train", "train-no-data", [], "data.path"),
    _ovr(
        "train", "train-unknown-optim", ["data.path=x.csv", "optim=nosuch"], "optim", "nosuch", "lm"
    ),
    _ovr("evaluate", "evaluate-no-gt", ["input=x.clf"], "gt"),
    _ovr(
        "evaluate",
        "evaluate-bad-gt-mode",
        ["input=x.clf", "gt=corridor_loop", "gt_mode=nosuch"],
        "gt_mode",
        "nosuch",
    ),
    _ovr("groundtruth", "groundtruth-bad-method", ["method=nosuch"], "method", "nosuch"),
    _ovr("pipeline", "pipeline-no-widths", ["widths=[]"], "widths"),
    _ovr("pipeline", "pipeline-bad-select", ["select=nosuch"], "select", "nosuch"),
]


def _out_case(app: str, id_: str, where: Callable[[Inputs, Path], Path], args, *names) -> Case:
    # out= a place Hydra cannot make a run folder in; args(i) are the app's other arguments.
    def make(i: Inputs, w: Path):
        out = where(i, w)
        return [*args(i), f"out={out}"], ("out", *names)

    return Case(id_, app, make)


def _a_file(i: Inputs, w: Path) -> Path:
    w.mkdir(parents=True, exist_ok=True)
    f = w / "a_file"
    f.write_text("keep me\n")
    return f


def _under_a_file(i: Inputs, w: Path) -> Path:
    return _a_file(i, w) / "run"


def _in_unwritable(i: Inputs, w: Path) -> Path:
    return _unwritable(i) / "run"


_SIM = lambda i: ["duration_s=1", "progress=false"]  # noqa: E731
_CAL = lambda i: []  # noqa: E731
_SLAM_OK = lambda i: _slam(i.clf)  # noqa: E731
_TRAIN = lambda i: [f"data.path={i.csv}"]  # noqa: E731
CASES += [
    _out_case("slam", "slam-out-is-a-file", _a_file, _SLAM_OK, "a_file"),
    _out_case("slam", "slam-out-under-a-file", _under_a_file, _SLAM_OK, "a_file"),
    _out_case("slam", "slam-out-unwritable", _in_unwritable, _SLAM_OK, "cannot write"),
    _out_case("simulate", "simulate-out-is-a-file", _a_file, _SIM, "a_file"),
    _out_case("simulate", "simulate-out-unwritable", _in_unwritable, _SIM, "cannot write"),
    _out_case("calibrate", "calibrate-out-is-a-file", _a_file, _CAL, "a_file"),
    _out_case("calibrate", "calibrate-out-unwritable", _in_unwritable, _CAL, "cannot write"),
    _out_case("train", "train-out-is-a-file", _a_file, _TRAIN, "a_file"),
    _out_case(
        "evaluate",
        "evaluate-out-is-a-file",
        _a_file,
        lambda i: [f"input={i.clf}", "gt=corridor_loop"],
        "a_file",
    ),
    _out_case(
        "groundtruth",
        "groundtruth-out-is-a-file",
        _a_file,
        lambda i: ["world=corridor_loop"],
        "a_file",
    ),
    _out_case("pipeline", "pipeline-out-is-a-file", _a_file, lambda i: [], "a_file"),
]


def _train_case(id_: str, make_csv, *names: str, sidecar: bool = False) -> Case:
    # The line names the table, or (``sidecar``) the table's JSON sidecar.
    def make(i: Inputs, w: Path):
        path = make_csv(i)
        culprit = path.with_suffix(".json") if sidecar else path
        return [f"data.path={path}", f"out={w / 'out'}"], (culprit.name, *names)

    return Case(id_, "train", make)


def _csv_with_sidecar(i: Inputs, name: str, sidecar: bytes) -> Path:
    csv = i.write(f"{name}.csv", i.csv.read_text())
    i.write(f"{name}.json", sidecar)
    return csv


CASES += [
    _train_case("train-csv-missing", lambda i: i.path("nosuch.csv"), "not found"),
    _train_case("train-csv-empty", lambda i: i.write("empty.csv", "")),
    _train_case(
        "train-csv-no-columns", lambda i: i.write("cols.csv", "a,b\n1,2\n"), "true_distance"
    ),
    _train_case(
        "train-csv-not-a-number",
        lambda i: i.write("nan_text.csv", i.csv.read_text().replace("1.000,", "x,", 1)),
        "row",
    ),
    _train_case(
        "train-csv-nan", lambda i: i.write("nan.csv", i.csv.read_text() + "1.0,nan\n"), "non-finite"
    ),
    _train_case("train-csv-binary", lambda i: i.write("binary.csv", b"\xff\xfe\x00garbage" * 50)),
    _train_case(
        "train-csv-too-few-rows", lambda i: i.write("few.csv", "true_distance,reading\n1.0,1.01\n")
    ),
    _train_case(
        "train-sidecar-garbled",
        lambda i: _csv_with_sidecar(i, "side_bad", b"{not json"),
        sidecar=True,
    ),
    _train_case(
        "train-sidecar-not-object",
        lambda i: _csv_with_sidecar(i, "side_list", b"[1, 2]"),
        sidecar=True,
    ),
    _train_case(
        "train-sidecar-not-utf8",
        lambda i: _csv_with_sidecar(i, "side_bin", b"\xff\xfe\xfd"),
        sidecar=True,
    ),
]


def _export_case(id_: str, make_ckpt, *names: str, out=None) -> Case:
    def make(i: Inputs, w: Path):
        ckpt = make_ckpt(i)
        target = out(i, w) if out else w / "out" / "model.onnx"
        return [f"checkpoint={ckpt}", f"out={target}", "parity_readings=1000"], names or (
            Path(ckpt).name,
        )

    return Case(id_, "export", make)


CASES += [
    _export_case("export-ckpt-missing", lambda i: i.path("nosuch.ckpt")),
    _export_case("export-ckpt-junk", lambda i: i.write("junk2.ckpt", b"\x00junk" * 30)),
    _export_case("export-ckpt-empty", lambda i: i.write("empty.ckpt", b"")),
    _export_case("export-ckpt-pickle", lambda i: _evil_pickle(i, "evil2.ckpt")),
    _export_case("export-ckpt-onnx", lambda i: i.onnx),
    _export_case(
        "export-ckpt-wrong-payload",
        lambda i: _torch_file(i, "payload.ckpt", {"range_corrector": {"hidden": "x"}}),
    ),
    _export_case("export-ckpt-empty-folder", lambda i: i.write("emptydir/x.txt", "x").parent),
    _export_case(
        "export-out-unwritable",
        lambda i: i.ckpt,
        "out",
        "cannot write",
        out=lambda i, w: _unwritable(i) / "model.onnx",
    ),
    _export_case(
        "export-out-under-a-file",
        lambda i: i.ckpt,
        "out",
        "a_file",
        out=lambda i, w: _a_file(i, w) / "m.onnx",
    ),
    _export_case(
        "export-out-is-a-folder", lambda i: i.ckpt, "out", ".onnx", out=lambda i, w: i.root
    ),
    Case(
        "export-bad-opset",
        "export",
        lambda i, w: ([f"checkpoint={i.ckpt}", f"out={w / 'm.onnx'}", "opset=5"], ("opset", "5")),
    ),
]


def _torch_file(i: Inputs, name: str, obj) -> Path:
    path = i.path(name)
    torch.save(obj, path)
    return path


def _bag_case(id_: str, make, *names: str) -> Case:
    # make(i, w) -> (input, output, model); the line must name ``names``.
    def build(i: Inputs, w: Path):
        src, dst, model = make(i, w)
        return [f"input={src}", f"output={dst}", f"corrector={model}", "progress=false"], names

    return Case(id_, "correct-bag", build)


CASES += [
    _bag_case(
        "correct-bag-undecodable-scan",
        lambda i, w: (_edit_scans(i, "cb_junk", lambda k, m: b"\x00\x01"), w / "o", i.onnx),
        "cb_junk",
        "/scan",
    ),
    _bag_case(
        "correct-bag-output-unwritable",
        lambda i, w: (i.ros2, _unwritable(i) / "o", i.onnx),
        "output",
        "cannot write",
    ),
    _bag_case(
        "correct-bag-output-under-a-file",
        lambda i, w: (i.ros2, _a_file(i, w) / "o", i.onnx),
        "output",
        "a_file",
    ),
    _bag_case(
        "correct-bag-input-missing", lambda i, w: (i.path("nosuch"), w / "o", i.onnx), "nosuch"
    ),
    _bag_case(
        "correct-bag-input-truncated",
        lambda i, w: (_truncated(i, i.ros1, "cb_cut.bag"), w / "o.bag", i.onnx),
        "cb_cut.bag",
    ),
    _bag_case(
        "correct-bag-model-junk",
        lambda i, w: (i.ros2, w / "o", i.write("cb_junk.onnx", b"junk" * 10)),
        "cb_junk.onnx",
    ),
    _bag_case("correct-bag-model-is-ckpt", lambda i, w: (i.ros2, w / "o", i.ckpt), "model.ckpt"),
    _bag_case("correct-bag-output-is-input", lambda i, w: (i.ros2, i.ros2, i.onnx), "output"),
    _bag_case("correct-bag-output-exists", lambda i, w: (i.ros2, i.mcap, i.onnx), "overwrite"),
    _bag_case(
        "correct-bag-no-scan-topic",
        lambda i, w: (
            write_bag(i.path("cb_noscan"), _log(), topics=BagTopics(scan="/s2")),
            w / "o",
            i.onnx,
        ),
        "/scan",
    ),
    _bag_case("correct-bag-ros1-to-folder", lambda i, w: (i.ros1, w / "o", i.onnx), ".bag"),
    Case(
        "correct-bag-bad-nonfinite",
        "correct-bag",
        lambda i, w: (
            [f"input={i.ros2}", f"output={w / 'o'}", f"corrector={i.onnx}", "nonfinite=drop"],
            ("nonfinite", "drop"),
        ),
    ),
    Case(
        "correct-bag-nothing-given", "correct-bag", lambda i, w: ([], ("input", "output", "model"))
    ),
]


def _gt_map(i: Inputs, stem: str, pgm: bytes | None) -> Path:
    # A copy of the valid map whose YAML names <stem>.pgm: absent (None) or holding ``pgm``.
    text = i.map_yaml.read_text().replace("map.pgm", f"{stem}.pgm")
    if pgm is not None:
        i.write(f"{stem}.pgm", pgm)
    return i.write(f"{stem}.yaml", text)


def _eval_case(id_: str, make, *names: str) -> Case:
    def build(i: Inputs, w: Path):
        args, n = make(i)
        return [*args, f"out={w / 'out'}", "progress=false", "tensorboard=false", "trials=1"], (
            *n,
            *names,
        )

    return Case(id_, "evaluate", build)


CASES += [
    _eval_case(
        "evaluate-corrector-junk",
        lambda i: (
            [f"input={i.ros2}", f"gt={i.map_yaml}", f"corrector={i.write('ev.onnx', b'x')}"],
            ("ev.onnx",),
        ),
    ),
    _eval_case(
        "evaluate-corrector-missing",
        lambda i: (
            [f"input={i.ros2}", f"gt={i.map_yaml}", "corrector=nosuch.onnx"],
            ("nosuch.onnx",),
        ),
    ),
    _eval_case(
        "evaluate-gt-unknown-world", lambda i: ([f"input={i.ros2}", "gt=nosuch"], ("nosuch",))
    ),
    _eval_case(
        "evaluate-gt-garbled-yaml",
        lambda i: (
            [f"input={i.ros2}", f"gt={i.write('gt_bad.yaml', 'image: [unclosed')}"],
            ("gt_bad.yaml",),
        ),
    ),
    _eval_case(
        "evaluate-gt-missing-pgm",
        lambda i: ([f"input={i.ros2}", f"gt={_gt_map(i, 'gt_nopgm', None)}"], ("gt_nopgm.pgm",)),
    ),
    _eval_case(
        "evaluate-gt-garbled-pgm",
        lambda i: (
            [f"input={i.ros2}", f"gt={_gt_map(i, 'gt_junk', b'P5 junk')}"],
            ("gt_junk.pgm",),
        ),
    ),
    _eval_case(
        "evaluate-gt-truncated-pgm",
        lambda i: (
            [
                f"input={i.ros2}",
                f"gt={_gt_map(i, 'gt_cut', i.map_yaml.with_suffix('.pgm').read_bytes()[:-100])}",
            ],
            ("gt_cut.pgm",),
        ),
    ),
    Case(
        "groundtruth-poses-without-truth",
        "groundtruth",
        lambda i, w: (
            ["method=poses", f"input={i.clf}", f"out={w / 'out'}"],
            ("log.clf", "ground-truth"),
        ),
    ),
    Case(
        "simulate-map-world-garbled",
        "simulate",
        lambda i, w: (
            [
                f"world={i.write('world_bad.yaml', 'resolution: [')}",
                f"out={w / 'out'}",
                "duration_s=1",
            ],
            ("world_bad.yaml",),
        ),
    ),
    Case(
        "simulate-route-missing",
        "simulate",
        lambda i, w: (
            ["route=nosuch_route.yaml", f"out={w / 'out'}", "duration_s=1"],
            ("nosuch_route.yaml",),
        ),
    ),
    Case(
        "evaluate-summary-missing",
        "evaluate-summary",
        lambda i, w: ([str(w / "nosuch")], ("nosuch",)),
    ),
    Case("sweep-summary-missing", "sweep-summary", lambda i, w: ([str(w / "nosuch")], ("nosuch",))),
    Case(
        "sweep-summary-nothing-finished",
        "sweep-summary",
        lambda i, w: (
            [str(i.write("sweep/h=5/failed.json", "[1]").parent.parent)],
            ("sweep", "no finished run"),
        ),
    ),
    Case(
        "evaluate-summary-empty",
        "evaluate-summary",
        lambda i, w: ([str(i.write("evsum/readme.txt", "x").parent)], ("evsum",)),
    ),
]


def _snapshot(folder: Path) -> dict[str, bytes | None]:
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(folder.rglob("*"))
    }


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_writes_nothing(case: Case, inputs: Inputs, tmp_path: Path):
    work = tmp_path / "work"
    work.mkdir()
    args, culprits = case.make(inputs, work)
    before = _snapshot(inputs.root)
    code, stdout, stderr = run_app(case.app, args, cwd=work)
    check_failure(code, stdout, stderr, culprits)
    # Nothing half-written: the run folder holds at most Hydra's own files, the work folder
    # nothing else (no output file, no temporary), and no input was touched.
    assert leftovers(work / "out") == []
    extra = sorted(p.name for p in work.iterdir() if p.name not in ("out", "a_file"))
    assert extra == [], extra
    if (work / "a_file").exists():
        assert (work / "a_file").read_text() == "keep me\n"
    after = _snapshot(inputs.root)
    changed = [k for k in before if k in after and after[k] != before[k]]
    assert changed == [], changed
    assert not inputs.pickle_marker.exists(), "a checkpoint's pickle was executed"


def test_the_corpus_is_big_enough():
    """The issue asks for at least 60 cases across every CLI."""
    apps = {c.app for c in CASES}
    assert len(CASES) >= 60 and len({c.id for c in CASES}) == len(CASES)
    assert apps == {
        "slam", "simulate", "calibrate", "train", "export", "correct-bag", "evaluate",
        "groundtruth", "pipeline", "evaluate-summary", "sweep-summary",
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The installed console scripts (a subprocess each: the same contract, end to end)

BIN = Path(sys.executable).parent


def _script(i: Inputs, w: Path, which: str) -> tuple[list[str], tuple[str, ...]]:
    out = w / "out"
    if which == "slam-out-file":
        return ["slam-ann-slam", f"input={i.clf}", f"out={_a_file(i, w)}"], ("out", "a_file")
    if which == "simulate-sensor":
        return ["slam-ann-simulate", "sensor=nosuch", f"out={out}"], ("sensor", "gazebo, lds01")
    if which == "export-unwritable":
        # A subprocess does not see _deny_writes: for root, a folder under a file is the place
        # the kernel itself refuses.
        place = _unwritable(i) if os.geteuid() != 0 else _a_file(i, w) / "sub"
        target = place / "m.onnx"
        return ["slam-ann-export", f"checkpoint={i.ckpt}", f"out={target}"], ("out",)
    bag = _edit_scans(i, "sub_junk", lambda k, m: b"\x00\x01")
    return (
        ["slam-ann-correct-bag", f"input={bag}", f"output={w / 'o'}", f"corrector={i.onnx}"],
        ("sub_junk", "cannot decode"),
    )


@pytest.mark.parametrize(
    "which", ["slam-out-file", "simulate-sensor", "export-unwritable", "correct-bag-input"]
)
def test_console_scripts_keep_the_contract(which: str, inputs: Inputs, tmp_path: Path):
    work = tmp_path / "work"
    work.mkdir()
    (script, *args), culprits = _script(inputs, work, which)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env.pop("HYDRA_FULL_ERROR", None)
    r = subprocess.run(
        [str(BIN / script), *args], capture_output=True, text=True, env=env, cwd=work, timeout=120
    )
    check_failure(r.returncode, r.stdout, r.stderr, culprits)
    assert leftovers(work / "out") == [] and not (work / "o").exists()
