"""Writes that are never half done: atomic files and folders, map pairs, simulated runs."""

from __future__ import annotations

import errno
import json
import os
import stat
from types import SimpleNamespace

import numpy as np
import pytest

from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io import atomic
from slam_ann.io.atomic import OutputError, atomic_path, write_text_atomic
from slam_ann.io.map_server import read_map, write_map


def _fail_on_call(monkeypatch, n: int):
    # os.replace that fails on its n-th call (1-based): an interruption between two renames.
    real, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == n:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    return calls


def test_unwritable_folder_is_an_output_error_naming_the_output(tmp_path):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    with pytest.raises(OutputError, match=r"model.onnx: cannot write here: "):
        write_text_atomic(a_file / "model.onnx", "data")
    assert a_file.read_text() == "x"


def test_replacing_a_folder_keeps_the_old_one_until_the_new_one_is_in_place(tmp_path, monkeypatch):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "old.db3").write_text("old")
    _fail_on_call(monkeypatch, 2)  # the old folder moved aside, the new one fails to arrive
    with pytest.raises(OutputError), atomic_path(bag) as tmp:
        tmp.mkdir()
        (tmp / "new.db3").write_text("new")
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]  # put back; no temporary left
    assert (bag / "old.db3").read_text() == "old"
    monkeypatch.undo()
    with atomic_path(bag) as tmp:
        tmp.mkdir()
        (tmp / "new.db3").write_text("new")
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]
    assert [p.name for p in bag.iterdir()] == ["new.db3"]


def _map(n: int, origin: float) -> OccupancyMap:
    occ = np.zeros((n, n))
    occ[0, :] = 1.0
    return OccupancyMap(occ, GridSpec(origin, origin, 0.05, n, n))


def test_an_interrupted_map_overwrite_never_leaves_a_mismatched_pair(tmp_path, monkeypatch):
    yaml_path = write_map(_map(10, 0.0), tmp_path / "map.yaml")
    old_yaml, old_pgm = yaml_path.read_text(), (tmp_path / "map.pgm").read_bytes()
    _fail_on_call(monkeypatch, 2)  # the PGM is renamed into place, the YAML is not
    with pytest.raises(OutputError):
        write_map(_map(20, -3.0), yaml_path)
    monkeypatch.undo()
    new_pgm = (tmp_path / "map.pgm").read_bytes()
    # Either the old pair, or no YAML at all: never the new image under the old origin.
    if yaml_path.exists():
        assert yaml_path.read_text() == old_yaml and new_pgm == old_pgm
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    write_map(_map(20, -3.0), yaml_path)
    m = read_map(yaml_path)
    assert m.grid.width == 20 and m.grid.origin_x == -3.0


def test_write_run_cleanup_spares_what_an_earlier_run_left(tmp_path, monkeypatch):
    from slam_ann.io import rosbag
    from slam_ann.sim.record import write_run

    earlier = tmp_path / "bag"
    earlier.mkdir()
    (earlier / "metadata.yaml").write_text("earlier run\n")

    def failing_write_bag(path, *args, **kwargs):
        raise OutputError(f"{path}: cannot write here: No space left on device")

    monkeypatch.setattr(rosbag, "write_bag", failing_write_bag)
    with pytest.raises(OutputError):
        write_run(SimpleNamespace(log=None, odom_stream=None), tmp_path)
    assert (earlier / "metadata.yaml").read_text() == "earlier run\n"


def test_sweep_summary_never_leaves_a_stale_best_checkpoint(tmp_path):
    from slam_ann_training.sweep_summary import summarise

    run = tmp_path / "model.hidden=5"
    run.mkdir()
    metrics = {"hidden": 5, "optim": "lm", "test": {"raw_mse": 3e-4, "corrected_mse": 1e-4}}
    (run / "metrics.json").write_text(json.dumps(metrics))
    (tmp_path / "best.ckpt").write_bytes(b"from an earlier sweep")
    s = summarise(tmp_path)
    assert not (tmp_path / "best.ckpt").exists()
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["run"] == "model.hidden=5" and best["checkpoint"] is None
    assert "no best.ckpt" in s["message"]
    (run / "model.ckpt").write_bytes(b"ckpt 5")
    summarise(tmp_path)
    assert (tmp_path / "best.ckpt").read_bytes() == b"ckpt 5"
    assert (
        json.loads((tmp_path / "best.json").read_text())["checkpoint"]
        == "model.hidden=5/model.ckpt"
    )


def _killed_writes(folder, monkeypatch):
    # What SIGKILL leaves: no finally runs, so each write's temporary stays beside its name.
    monkeypatch.setattr(atomic, "_remove", lambda path: None)
    with pytest.raises(KeyboardInterrupt), atomic_path(folder / "report.json") as tmp:
        tmp.write_text('{"half": ')
        raise KeyboardInterrupt
    bag = folder / "run" / "bag"
    bag.mkdir(parents=True)
    with pytest.raises(KeyboardInterrupt), atomic_path(bag) as tmp:
        tmp.mkdir()
        (tmp / "run.db3").write_bytes(b"half a bag")
        raise KeyboardInterrupt
    real, calls = os.replace, []

    def replace(src, dst):  # killed between the renames: the old bag stays aside
        calls.append(dst)
        if len(calls) > 1:
            raise OSError(errno.EIO, "killed", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OutputError), atomic_path(bag) as tmp:
        tmp.mkdir()
    monkeypatch.undo()


def test_remove_leftovers_takes_only_the_temporaries_a_killed_run_left(tmp_path, monkeypatch):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("a: 1\n")
    for name in ("report.md", ".notes.tmp", "model.onnx"):
        (tmp_path / name).write_text("mine")
    _killed_writes(tmp_path, monkeypatch)
    left = sorted(p.name for p in tmp_path.rglob(".*") if atomic.LEFTOVER.match(p.name))
    assert left[0].startswith(".bag.") and left[-1].startswith(".report.json.")
    assert {p.suffix for p in tmp_path.rglob(".bag.*")} == {".tmp", ".old"}
    removed = atomic.remove_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == left
    # The user's files stay; the bag is gone too (moved aside when killed): no marker lists it.
    kept = ".hydra .hydra/config.yaml .notes.tmp model.onnx report.md run".split()
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == kept
    assert atomic.remove_leftovers(tmp_path) == []


def test_atomic_module_keeps_no_probe_files(tmp_path):
    atomic.check_output_folder(tmp_path)
    assert list(tmp_path.iterdir()) == []


def _record_fsync_and_replace(monkeypatch):
    # (what, inode, is a folder) per os.fsync and ("replace", dst) per os.replace, in order.
    real_fsync, real_replace, events = os.fsync, os.replace, []

    def fsync(fd):
        st = os.fstat(fd)
        events.append(("fsync", st.st_ino, stat.S_ISDIR(st.st_mode)))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", os.path.basename(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return events


def test_a_file_is_fsynced_before_its_rename_and_its_folder_after(tmp_path, monkeypatch):
    events = _record_fsync_and_replace(monkeypatch)
    out = write_text_atomic(tmp_path / "metrics.json", "{}\n")
    file_ino, dir_ino = out.stat().st_ino, tmp_path.stat().st_ino  # a rename keeps the inode
    assert events == [
        ("fsync", file_ino, False),
        ("replace", "metrics.json"),
        ("fsync", dir_ino, True),
    ]


def test_a_folder_is_fsynced_file_by_file_before_its_rename(tmp_path, monkeypatch):
    events = _record_fsync_and_replace(monkeypatch)
    with atomic_path(tmp_path / "bag") as tmp:
        (tmp / "sub").mkdir(parents=True)
        (tmp / "metadata.yaml").write_text("m\n")
        (tmp / "sub" / "bag_0.db3").write_bytes(b"db")
    bag = tmp_path / "bag"
    ino = {
        p: p.stat().st_ino
        for p in (bag, bag / "sub", bag / "metadata.yaml", bag / "sub" / "bag_0.db3")
    }
    cut = events.index(("replace", "bag"))
    before = set(events[:cut])
    assert before == {
        ("fsync", ino[bag / "metadata.yaml"], False),
        ("fsync", ino[bag / "sub" / "bag_0.db3"], False),
        ("fsync", ino[bag], True),
        ("fsync", ino[bag / "sub"], True),
    }
    assert events[cut + 1 :] == [("fsync", tmp_path.stat().st_ino, True)]


def test_folders_that_cannot_be_opened_or_fsynced_are_skipped(tmp_path, monkeypatch):
    # Windows cannot open a folder; some file systems answer EINVAL to a folder's fsync.
    real_open, real_fsync = os.open, os.fsync

    def no_dirs(path, flags, *args, **kwargs):
        if os.path.isdir(path):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", no_dirs)
    assert write_text_atomic(tmp_path / "a.txt", "a").read_text() == "a"
    monkeypatch.setattr(os, "open", real_open)

    def no_dir_fsync(fd):
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", no_dir_fsync)
    assert write_text_atomic(tmp_path / "b.txt", "b").read_text() == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_a_failed_fsync_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    out = write_text_atomic(tmp_path / "model.json", "old")

    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fsync", failing)
    with pytest.raises(OutputError, match=r"model.json: cannot write here: Input/output error"):
        write_text_atomic(out, "new")
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["model.json"]
