"""A seeded mutation fuzzer of every input reader: a broken file is read or refused in one line.

Each case starts from a small VALID input (bags, CARMEN logs, maps, calibration tables, spans,
TUM trajectories and an ONNX corrector, built once per module from the committed slices in
``tests/data/`` and the same small synthetic inputs ``tests/integration/test_bad_inputs.py``
makes), applies one mutation drawn by ``random.Random(f"{family}:{seed}")`` and hands the result
to the library function the console commands call (``open_log``, ``read_map``,
``read_calibration_table``, ``read_spans``, ``read_tum``, ``OnnxRangeCorrector.from_onnx``),
in this process.

Mutations (``MUTATORS``): bytes flipped, the file truncated at a random offset, a chunk deleted,
duplicated or overwritten with random bytes; lines deleted, duplicated or swapped; a token
(a number) replaced by ``nan``/``inf``/``-1``/``0``/``1e308``/``abc``/nothing/..., a field added
or removed; YAML and JSON trees edited (a key dropped, a value's type changed, a list shortened
or lengthened, a key added); SQLite pages zeroed, randomised, copied, swapped, dropped or cut,
and header fields of the database overwritten; one number of one bag message (a range, a stamp,
a pose, a LaserScan field) set to a bad value and re-serialised; a PGM header's tokens edited;
an ONNX file's metadata, I/O declaration or weights edited through its protobuf. ``FAMILIES``
pairs each input with the mutations that fit it (17 families).

Each outcome is classified:

(a) **accepted**: the reader returned, and the object is complete and valid. Per family:
    a ``ScanLog`` (bags, CARMEN) has ``T >= 1`` scans and ``B >= 1`` beams, ``ranges (T, B)``
    float32 finite and >= 0, ``angles (B,)`` finite, ``stamps (T,)`` finite and strictly
    increasing, ``odom (T, 3)`` finite, ``gt_poses`` None or ``(T, 3)`` finite,
    ``intensities`` None or ``(T, B)`` finite, and a laser with finite ``range_min`` >= 0 below
    a ``range_max`` that is > 0 and not NaN, finite ``time_increment``/``scan_time``/mount;
    an ``OccupancyMap`` has ``occupancy (H, W)`` float32 (H, W >= 1, the grid's shape) holding
    values in [0, 1] or NaN, a finite resolution > 0, a finite origin and a finite extent;
    a ``CalibrationTable`` has equal-length finite float64 columns (``M >= 0`` rows: training
    refuses a table too small for it with its own error), a ``str`` profile and an ``int`` unit;
    spans are ``(S, 3)`` with ``S >= 1``, finite, ``end > start``, ``true_distance > 0``,
    non-overlapping, with increasing positive line numbers; a ``Trajectory`` has ``T >= 1``
    finite, strictly increasing stamps and finite ``(T, 3)`` poses with yaw in [-pi, pi];
    an ``OnnxRangeCorrector`` has a valid band and features and corrects a test scan (readings
    in and out of its band, 0.0) to finite float32 values of the scan's shape, 0.0 kept.
(b) **refused**: a ``SlamAnnError`` (or subclass) whose message is one line and names the
    input: the case's name ``<family>-s<seed>`` appears in it (every file of a case lives in a
    folder of that name, and a single-file input carries the name too, so a path or a bare file
    name both count; a bare ``metadata.yaml`` or ``ros2_0.db3`` does not).
(c) anything else **fails** the test, naming the family, seed and mutation: another exception
    type escaping the reader, a multi-line message, a message that does not name the input, an
    accepted object that breaks (a), or a case that runs past ``CASE_LIMIT_S`` (a hang;
    ``signal.setitimer`` interrupts it). A crash of the interpreter ends the run; ``pytest -v``
    shows the case that was running. A failing case keeps its files (the path is in the
    message); a passing one removes them.

A case replays by its test id: ``pytest 'tests/fuzz/test_fuzz_boundary.py::test_reader[tum-17]'``
(add ``-m slow`` for a seed of the slow range). The default run holds 220 cases
(``DEFAULT_CASES``, ~10 s on 2 cores); ``pytest -m slow tests/fuzz`` runs ``SLOW_CASES`` = 200
more per family (3400, ~2 min). A sample also runs through the console commands as
subprocesses (``test_console_command``): exit status 0 with every output written, or status 1
whose last stderr line starts with ``error:`` and names the input, and no traceback.
"""

from __future__ import annotations

import contextlib
import gzip
import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from slam_ann.errors import SlamAnnError
from slam_ann.geometry import wrap_angle
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.calibration import CalibrationTable, write_calibration_table
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.map_server import write_map
from slam_ann.io.rosbag import write_bag
from slam_ann.io.tum import write_tum
from slam_ann.sensor.corrector import CorrectorInfo, RangeCorrector
from slam_ann.trajectory import Trajectory

DATA_DIR = Path(__file__).parents[1] / "data"
#: Seconds one in-process case may take before it counts as a hang (a read takes ~0.1 s).
CASE_LIMIT_S = 20.0
#: Seconds one console command may take (a start costs ~3 s of imports).
CLI_LIMIT_S = 180.0
T0 = 1.7e9  # s, the synthetic logs' first stamp
T_SCANS, BEAMS = 20, 90  # the synthetic bag: small, so every read is quick

# ---------------------------------------------------------------------------------------------
# Mutations: (data, rng) -> (mutated data, what was done)

Mutator = Callable[[bytes, random.Random], tuple[bytes, str]]

#: What a number may become: the values a hand edit, a bad driver or bit rot produce.
BAD_TOKENS = (
    "nan", "NaN", "inf", "-inf", "-1", "0", "1e308", "-1e308", "1e-320", "1e999", "abc", "",
    "99999999999999999999", "0x10", "1,5", "\xb5", "-0", "2.5.1",
)  # fmt: skip
#: What a YAML / JSON value may become.
BAD_VALUES = (
    None, True, "abc", "", -1, 0, 1e308, math.nan, math.inf, [], {}, [1, 2], {"a": 1},
    "1e999", 2**63,
)  # fmt: skip
NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
TOKEN = re.compile(rb"[^\s,]+")


def flip_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    if not data:
        return data, "flip nothing (empty)"
    out = bytearray(data)
    k = rng.choice((1, 1, 2, 3, 8, 32))
    where = sorted(rng.randrange(len(out)) for _ in range(k))
    for i in where:
        out[i] ^= rng.randrange(1, 256)
    return bytes(out), f"flip {k} byte(s) at {where[:6]}"


def truncate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    n = rng.randrange(len(data)) if data else 0
    return data[:n], f"truncate to {n} of {len(data)} bytes"


def _chunk(data: bytes, rng: random.Random) -> tuple[int, int]:
    start = rng.randrange(len(data)) if data else 0
    size = rng.randint(1, max(1, min(len(data) - start, rng.choice((4, 64, 1024, len(data) // 4)))))
    return start, size


def delete_chunk(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    a, n = _chunk(data, rng)
    return data[:a] + data[a + n :], f"delete {n} bytes at {a}"


def duplicate_chunk(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    a, n = _chunk(data, rng)
    return data[: a + n] + data[a : a + n] + data[a + n :], f"duplicate {n} bytes at {a}"


def randomise_chunk(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    a, n = _chunk(data, rng)
    return data[:a] + rng.randbytes(n) + data[a + n :], f"overwrite {n} bytes at {a} at random"


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def delete_line(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = _lines(data)
    if not lines:
        return data, "delete no line (empty)"
    i = rng.randrange(len(lines))
    return b"".join(lines[:i] + lines[i + 1 :]), f"delete line {i + 1}"


def duplicate_line(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = _lines(data)
    if not lines:
        return data, "duplicate no line (empty)"
    i = rng.randrange(len(lines))
    line = lines[i] if lines[i].endswith(b"\n") else lines[i] + b"\n"
    return b"".join(lines[:i] + [line] + lines[i:]), f"duplicate line {i + 1}"


def swap_lines(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = _lines(data)
    if len(lines) < 2:
        return data, "swap no lines (fewer than 2)"
    i, j = sorted(rng.sample(range(len(lines)), 2))
    if rng.random() < 0.5:
        j = min(i + 1, len(lines) - 1)  # neighbours: a stamp that goes back by one scan
    lines = [ln if ln.endswith(b"\n") else ln + b"\n" for ln in lines]
    lines[i], lines[j] = lines[j], lines[i]
    return b"".join(lines), f"swap lines {i + 1} and {j + 1}"


def _token_in_a_line(data: bytes, rng: random.Random, pattern: re.Pattern) -> re.Match | None:
    # A line first, then a token in it: sparse lines (headers, PARAM) get their share of edits.
    lines = _lines(data)
    order = list(range(len(lines)))
    rng.shuffle(order)
    starts = np.cumsum([0] + [len(ln) for ln in lines])
    for i in order[:50]:
        found = list(pattern.finditer(data, int(starts[i]), int(starts[i + 1])))
        if found:
            return rng.choice(found)
    return None


def replace_token(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    m = _token_in_a_line(data, rng, NUMBER if rng.random() < 0.85 else TOKEN)
    if m is None:
        return data, "replace no token (none found)"
    new = rng.choice(BAD_TOKENS).encode("latin-1")
    where = data.count(b"\n", 0, m.start()) + 1
    return (
        data[: m.start()] + new + data[m.end() :],
        f"line {where}: replace {m[0][:20]!r} by {new!r}",
    )


def add_token(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    m = _token_in_a_line(data, rng, TOKEN)
    if m is None:
        return data, "add no token (none found)"
    sep = b"," if data[m.end() : m.end() + 1] == b"," else b" "
    new = rng.choice((b"1.0", b"0", b"abc", b"nan", b""))
    where = data.count(b"\n", 0, m.start()) + 1
    return data[: m.end()] + sep + new + data[m.end() :], f"line {where}: add field {new!r}"


def remove_token(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    m = _token_in_a_line(data, rng, TOKEN)
    if m is None:
        return data, "remove no token (none found)"
    end = m.end() + (1 if data[m.end() : m.end() + 1] in (b",", b" ") else 0)
    where = data.count(b"\n", 0, m.start()) + 1
    return data[: m.start()] + data[end:], f"line {where}: remove field {m[0][:20]!r}"


def _tree_paths(node: Any, path: tuple = ()) -> Iterator[tuple]:
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _tree_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _tree_paths(v, (*path, i))


def _edit_tree(doc: Any, rng: random.Random) -> tuple[Any, str]:
    paths = list(_tree_paths(doc))
    path = rng.choice(paths)
    if not path:
        return rng.choice(BAD_VALUES), "replace the whole document"
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key, value = path[-1], parent[path[-1]]
    ops = ["drop", "retype", "retype", "add"]
    if isinstance(value, list) and value:
        ops += ["shorten", "lengthen"]
    op = rng.choice(ops)
    where = "/".join(str(p) for p in path)
    if op == "drop":
        del parent[key]
        return doc, f"drop {where}"
    if op == "add":
        if isinstance(parent, dict):
            parent[f"extra_{rng.randrange(100)}"] = rng.choice(BAD_VALUES)
        else:
            parent.insert(key, rng.choice(BAD_VALUES))
        return doc, f"add a field beside {where}"
    if op == "shorten":
        parent[key] = value[: rng.randrange(len(value))]
        return doc, f"shorten {where} to {len(parent[key])} of {len(value)}"
    if op == "lengthen":
        parent[key] = [*value, value[-1]]
        return doc, f"lengthen {where} by one"
    new = rng.choice((*BAD_VALUES, str(value), [value]))
    parent[key] = new
    return doc, f"set {where} to {new!r}"[:160]


def edit_yaml(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    doc, what = _edit_tree(yaml.safe_load(data), rng)
    return yaml.safe_dump(doc, sort_keys=False).encode(), f"YAML: {what}"


def edit_json(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    doc, what = _edit_tree(json.loads(data), rng)
    return json.dumps(doc, indent=2).encode(), f"JSON: {what}"


def _pages(data: bytes) -> int:
    size = int.from_bytes(data[16:18], "big")
    return 65536 if size == 1 else size


def sqlite_page(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """Damage whole SQLite pages (the file stays a whole number of pages unless cut)."""
    size = _pages(data)
    n = len(data) // size
    pages = [bytearray(data[i * size : (i + 1) * size]) for i in range(n)]
    i, j = rng.randrange(n), rng.randrange(n)
    op = rng.choice(("zero", "random", "copy", "swap", "drop", "cut", "dup", "flip", "btree"))
    if op == "zero":
        pages[i] = bytearray(size)
    elif op == "random":
        pages[i] = bytearray(rng.randbytes(size))
    elif op == "copy":
        pages[j] = bytearray(pages[i])
    elif op == "swap":
        pages[i], pages[j] = pages[j], pages[i]
    elif op == "drop":
        del pages[i]
    elif op == "cut":
        pages = pages[: max(1, i)]
    elif op == "dup":
        pages.insert(i, bytearray(pages[i]))
    elif op == "flip":
        for _ in range(rng.choice((1, 4, 16))):
            pages[i][rng.randrange(size)] ^= rng.randrange(1, 256)
    else:  # the b-tree page header: type, freeblock, cell count, content start, fragmented
        head = 100 if i == 0 else 0
        k = head + rng.randrange(8)
        pages[i][k] = rng.choice((0, 1, 2, 5, 10, 13, 0x7F, 0xFF))
        op = f"btree header byte {k - head}"
    return b"".join(pages), f"sqlite: {op} page {i} (page {j}) of {n}"


def sqlite_header(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """Overwrite one 4-byte field of the 100-byte database header (page count, freelist, ...)."""
    offset = rng.choice((24, 28, 32, 36, 40, 44, 48, 52, 56, 60, 64, 92, 96))
    value = rng.choice((0, 1, 2, 0x7FFFFFFF, 0xFFFFFFFF, rng.randrange(1 << 32)))
    out = data[:offset] + value.to_bytes(4, "big") + data[offset + 4 :]
    return out, f"sqlite header field at {offset} := {value:#x}"


def _leaves(msg: Any) -> Iterator[tuple[Any, str, int | None]]:
    # (owner, field, index or None) of every number in a rosbags message
    for name in getattr(msg, "__dataclass_fields__", {}):
        value = getattr(msg, name)
        if isinstance(value, bool | int | float):
            yield msg, name, None
        elif isinstance(value, np.ndarray) and value.dtype.kind in "fiu":
            yield from ((msg, name, i) for i in range(value.size))
        elif isinstance(value, list):
            for item in value:
                yield from _leaves(item)
        elif hasattr(value, "__dataclass_fields__"):
            yield from _leaves(value)


def edit_bag_message(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """Set one number of one message of a ROS 2 sqlite bag (a range, a stamp, a pose, a
    LaserScan field) to a bad value, re-serialised: a token edit inside the bag."""
    import sqlite3
    import tempfile

    from slam_ann.io.rosbag import typestore_for

    store = typestore_for("ros2")
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bag.db3"
        db.write_bytes(data)
        con = sqlite3.connect(db)
        rows = con.execute(
            "SELECT m.id, m.data, t.name, t.type FROM messages m JOIN topics t ON m.topic_id = t.id"
        ).fetchall()
        row, raw, topic, msgtype = rng.choice(rows)
        msg = store.deserialize_cdr(raw, msgtype)
        owner, name, index = rng.choice(list(_leaves(msg)))
        value = getattr(owner, name)
        if index is not None:  # an array element (ranges, intensities, covariance)
            arr = np.array(value)  # deserialised arrays are read-only views
            bad = rng.choice((math.nan, math.inf, -math.inf, -1.0, 0.0, 1e38))
            if arr.dtype.kind != "f":
                bad = rng.choice((0, 1, int(np.iinfo(arr.dtype).max)))
            arr[index] = bad
            object.__setattr__(owner, name, arr)
            what = f"{topic} {type(owner).__name__}.{name}[{index}] := {bad}"
        else:
            if isinstance(value, float):
                bad = rng.choice((math.nan, math.inf, -1.0, 0.0, 1e38))  # fits float32
            else:
                bad = rng.choice((0, 1, 2**31 - 1))  # representable in every int field
            object.__setattr__(owner, name, type(value)(bad))
            what = f"{topic} {type(owner).__name__}.{name} := {bad}"
        new = store.serialize_cdr(msg, msgtype)
        con.execute("UPDATE messages SET data = ? WHERE id = ?", (new, row))
        con.commit()
        con.close()
        return db.read_bytes(), what


def pgm_header(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    """Edit a token of a PGM header (magic, width, height, maxval) or the byte after it."""
    head = re.match(rb"P[25](?:\s+(?:#[^\n]*\n\s*)*\d+){3}", data)
    end = head.end() if head else min(len(data), 40)
    edit = rng.choice((replace_token, add_token, remove_token, flip_bytes, "separator"))
    if edit == "separator":
        sep = rng.choice((b"", b"  ", b"\r\n", b"x"))
        return data[:end] + sep + data[end + 1 :], f"PGM raster separator := {sep!r}"
    new, what = edit(data[:end], rng)
    return new + data[end:], f"PGM header: {what}"


def edit_onnx(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    import onnx
    from onnx import TensorProto, numpy_helper

    model = onnx.load_from_string(data)
    op = rng.choice(("meta", "meta", "meta", "io", "weight"))
    if op == "meta":
        props = model.metadata_props
        k = rng.randrange(len(props))
        kind = rng.choice(("drop", "value", "value", "add"))
        if kind == "drop":
            what = f"drop metadata {props[k].key}"
            del props[k]
        elif kind == "value":
            new = rng.choice(
                (*BAD_TOKENS, "reading,beam_angle", "reading,reading", "intensity", "2", "{")
            )
            what = f"metadata {props[k].key} := {new!r}"
            props[k].value = new
        else:
            e = props.add()
            e.key, e.value = rng.choice((("features", "reading"), ("extra", "1")))
            what = f"add metadata {e.key}={e.value}"
    elif op == "io":
        g = model.graph
        node = rng.choice((g.input[0], g.output[0]))
        t = node.type.tensor_type
        kind = rng.choice(("name", "dtype", "batch", "width", "rank"))
        if kind == "name":
            node.name = "x"
        elif kind == "dtype":
            t.elem_type = TensorProto.DOUBLE
        elif kind == "batch":
            t.shape.dim[0].dim_value = 3
        elif kind == "width":
            t.shape.dim[1].dim_value = rng.choice((0, 2, 7))
        else:
            t.shape.dim.add().dim_value = 1
        what = f"{node.name}: {kind} changed"
    else:
        init = rng.choice(list(model.graph.initializer))
        arr = numpy_helper.to_array(init).copy()
        if arr.size:
            flat = arr.reshape(-1)
            flat[rng.randrange(flat.size)] = rng.choice((math.nan, math.inf, 1e30, -1e30, 0.0))
        init.CopyFrom(numpy_helper.from_array(arr, init.name))
        what = f"weight {init.name} edited"
    return model.SerializeToString(), f"ONNX: {what}"


BYTES: tuple[Mutator, ...] = (flip_bytes, truncate, delete_chunk, duplicate_chunk, randomise_chunk)
TEXT: tuple[Mutator, ...] = (
    delete_line, duplicate_line, swap_lines, replace_token, replace_token, replace_token,
    add_token, remove_token,
)  # fmt: skip
MUTATORS = {
    "bytes": BYTES,
    "text": TEXT,
    "yaml": (edit_yaml,),
    "json": (edit_json,),
    "sqlite": (sqlite_page, sqlite_header),
    "message": (edit_bag_message,),
    "pgm": (pgm_header,),
    "onnx": (edit_onnx,),
}


# ---------------------------------------------------------------------------------------------
# Valid inputs, made once per module


def _bag_log() -> ScanLog:
    rng = np.random.default_rng(0)
    ranges = rng.uniform(0.3, 3.0, (T_SCANS, BEAMS)).astype(np.float32)
    odom = np.cumsum(np.full((T_SCANS, 3), [0.05, 0.0, 0.02]), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2])
    gt = odom + [1.0, 2.0, 0.0]
    gt[:, 2] = wrap_angle(gt[:, 2])
    laser = LaserInfo(0.12, 3.5, 1 / 1800, 0.2, (-0.032, 0.0, 0.0), "base_scan", "lds01")
    angles = np.deg2rad(np.arange(BEAMS, dtype=float) * 4.0)
    intens = rng.uniform(100, 4000, (T_SCANS, BEAMS)).astype(np.float32)
    stamps = T0 + 0.2 * np.arange(T_SCANS)
    return ScanLog(stamps, ranges, angles, odom, laser, gt_poses=gt, intensities=intens)


def _robotlaser_log() -> str:
    n, lines = 32, ["PARAM robot_frontlaser_offset 0.3 host 0\n"]
    rng = np.random.default_rng(1)
    for k in range(20):
        t, rx, rth = 10.0 + 0.1 * k, 0.05 * k, 0.01 * k
        ranges = " ".join(f"{v:.3f}" for v in rng.uniform(0.5, 7.0, n))
        rems = " ".join(f"{v:.2f}" for v in rng.uniform(0, 1, n))
        lines.append(
            f"ROBOTLASER1 0 -1.5707963 3.1415926 0.1013417 8.0 0.01 0 {n} {ranges} {n} {rems} "
            f"{rx + 0.3} 0.0 {rth} {rx} 0.0 {rth} 0.1 0 0.5 0.3 0 {t:.3f} host {t:.3f}\n"
        )
        lines.append(f"TRUEPOS {rx + 5} 0.0 {rth} {rx} 0.0 {rth} {t:.3f} host {t:.3f}\n")
    lines.append("RAWLASER1 whatever\n")
    return "".join(lines)


def _corrector() -> RangeCorrector:
    g = torch.Generator().manual_seed(1)
    info = CorrectorInfo(
        hidden=4, profile="lds01", range_min=0.12, range_max=3.5, train_mse=1e-4, test_mse=1e-4
    )
    m = RangeCorrector(4, info=info)
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 1e-3)
        m.set_normalisation(torch.tensor([[0.2], [3.4]]), torch.tensor([0.2, 3.4]))
    return m


def _p2(pgm: bytes) -> bytes:
    # The binary map as an ASCII P2 PGM (the text raster map_server reads too), 12 values a line.
    w, h, maxval = (int(v) for v in pgm.split(b"\n")[2].split() + pgm.split(b"\n")[3].split())
    pixels = np.frombuffer(pgm[-w * h :], dtype=np.uint8)
    rows = [" ".join(str(v) for v in pixels[i : i + 12]) for i in range(0, len(pixels), 12)]
    return f"P2\n# ascii copy\n{w} {h}\n{maxval}\n".encode() + "\n".join(rows).encode() + b"\n"


@dataclass(frozen=True)
class Valid:
    """A valid input: ``files`` (relative path -> bytes; ``@ID@`` in a path or in a file's bytes
    becomes the case id) and ``input``, the path a reader is given."""

    files: dict[str, bytes]
    input: str


def build_corpus(root: Path) -> dict[str, Valid]:
    """Every valid input the families start from (a few hundred KB in all)."""
    root.mkdir(parents=True, exist_ok=True)

    def folder(path: Path, prefix: str) -> dict[str, bytes]:
        return {f"{prefix}/{p.name}": p.read_bytes() for p in sorted(path.iterdir())}

    log = _bag_log()
    out: dict[str, Valid] = {
        "ros2": Valid(folder(write_bag(root / "ros2", log), "@ID@"), "@ID@"),
        "mcap": Valid(folder(write_bag(root / "mcap", log, storage="mcap"), "@ID@"), "@ID@"),
        "ros1": Valid(
            {"@ID@.bag": write_bag(root / "r.bag", log, fmt="ros1").read_bytes()}, "@ID@.bag"
        ),
    }
    with gzip.open(DATA_DIR / "mit-csail-300.clf.gz", "rb") as f:
        csail = f.read().splitlines(keepends=True)
    out["csail"] = Valid({"@ID@.clf": b"".join(csail[:123])}, "@ID@.clf")  # 120 FLASER lines
    intel_gz = (DATA_DIR / "intel-corrected-40.log.gz").read_bytes()
    out["intel"] = Valid({"@ID@.log": gzip.decompress(intel_gz)}, "@ID@.log")
    out["intel-gz"] = Valid({"@ID@.log.gz": intel_gz}, "@ID@.log.gz")
    out["robotlaser"] = Valid({"@ID@.log": _robotlaser_log().encode()}, "@ID@.log")

    world = (DATA_DIR / "turtlebot3_world.yaml").read_text()
    world = world.replace("turtlebot3_world.pgm", "@ID@.pgm")
    pgm = (DATA_DIR / "turtlebot3_world.pgm").read_bytes()
    out["map"] = Valid({"@ID@.yaml": world.encode(), "@ID@.pgm": pgm}, "@ID@.yaml")
    occ = np.zeros((24, 30))
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 1.0
    occ[5:9, 5:12] = np.nan
    small = write_map(OccupancyMap(occ, GridSpec(-1.0, -0.5, 0.05, 30, 24)), root / "m.yaml")
    p2_yaml = small.read_text().replace("m.pgm", "@ID@.pgm").encode()
    out["map-p2"] = Valid(
        {"@ID@.yaml": p2_yaml, "@ID@.pgm": _p2(small.with_suffix(".pgm").read_bytes())},
        "@ID@.yaml",
    )

    rng = np.random.default_rng(0)
    d = np.repeat(np.arange(0.2, 3.01, 0.2), 4)
    table = CalibrationTable(
        d, d + rng.normal(0, 0.01, d.shape), rng.uniform(-0.1, 0.1, d.shape), "lds01", 3,
        meta={"protocol": "wall", "sensor": {"profile": "lds01", "range_max": 3.5}, "seed": 0},
    )  # fmt: skip
    csv = write_calibration_table(table, root / "cal.csv")
    out["calibration"] = Valid(
        {"@ID@.csv": csv.read_bytes(), "@ID@.json": csv.with_suffix(".json").read_bytes()},
        "@ID@.csv",
    )
    spans = "start,end,true_distance\n# stand 1\n" + "".join(
        f"{T0 + 6 * k:.3f},{T0 + 6 * k + 4:.3f},{0.2 + 0.4 * k:.2f}\n" for k in range(6)
    )
    out["spans"] = Valid({"@ID@.csv": spans.encode()}, "@ID@.csv")
    stamps = T0 - 0.5 + 0.1 * np.arange(45)
    poses = np.c_[0.05 * np.arange(45), np.sin(np.arange(45) / 7), wrap_angle(np.arange(45) / 5)]
    tum = write_tum(root / "t.tum", Trajectory(stamps, poses))
    out["tum"] = Valid({"@ID@.tum": tum.read_bytes()}, "@ID@.tum")

    from slam_ann_export.onnx_export import export_corrector

    onnx_path = export_corrector(_corrector(), root / "model.onnx", parity_readings=1000).path
    out["onnx"] = Valid({"@ID@.onnx": onnx_path.read_bytes()}, "@ID@.onnx")
    return out


# ---------------------------------------------------------------------------------------------
# Families: a valid input, the file mutated, the mutations, the reader and the validity check


@dataclass(frozen=True)
class Family:
    """``valid``: the corpus entry; ``target``: which of its files is mutated; ``mutations``:
    keys of ``MUTATORS``; ``reader``: how the console commands read it; ``default``: cases in
    the default run."""

    name: str
    valid: str
    target: str
    mutations: tuple[str, ...]
    reader: str
    default: int
    options: dict[str, Any] = field(default_factory=dict)


FAMILIES = {
    f.name: f
    for f in (
        Family("carmen", "csail", "@ID@.clf", ("text", "text", "bytes"), "log", 16),
        Family(
            "carmen-odom",
            "intel",
            "@ID@.log",
            ("text", "text", "bytes"),
            "log",
            14,
            {"odometry": "odom"},
        ),  # fmt: skip
        Family("carmen-robotlaser", "robotlaser", "@ID@.log", ("text", "text", "bytes"), "log", 14),
        Family("carmen-gz", "intel-gz", "@ID@.log.gz", ("bytes",), "log", 10),
        Family("ros2-db3", "ros2", "@ID@/ros2_0.db3", ("sqlite", "sqlite", "bytes"), "log", 16),
        Family("ros2-message", "ros2", "@ID@/ros2_0.db3", ("message",), "log", 12),
        Family("ros2-metadata", "ros2", "@ID@/metadata.yaml", ("yaml", "yaml", "text"), "log", 12),
        Family("ros2-mcap", "mcap", "@ID@/mcap_0.mcap", ("bytes",), "log", 14),
        Family("ros1", "ros1", "@ID@.bag", ("bytes",), "log", 14),
        Family("map-yaml", "map", "@ID@.yaml", ("yaml", "yaml", "text", "bytes"), "map", 14),
        Family("map-pgm", "map", "@ID@.pgm", ("pgm", "pgm", "bytes"), "map", 10),
        Family("map-p2", "map-p2", "@ID@.pgm", ("pgm", "text", "text", "bytes"), "map", 10),
        Family(
            "calibration-csv",
            "calibration",
            "@ID@.csv",
            ("text", "text", "bytes"),
            "calibration",
            14,
        ),  # fmt: skip
        Family(
            "calibration-json",
            "calibration",
            "@ID@.json",
            ("json", "text", "bytes"),
            "calibration",
            8,
        ),  # fmt: skip
        Family("spans", "spans", "@ID@.csv", ("text", "text", "bytes"), "spans", 14),
        Family("tum", "tum", "@ID@.tum", ("text", "text", "bytes"), "tum", 14),
        Family("onnx", "onnx", "@ID@.onnx", ("onnx", "onnx", "bytes"), "onnx", 14),
    )
}
#: Cases per family in the default run and, on top, under ``-m slow``.
DEFAULT_CASES = {name: f.default for name, f in FAMILIES.items()}
SLOW_CASES = 200


def _read(family: Family, path: Path) -> Any:
    """The reader the console commands call for this kind of input."""
    if family.reader == "log":
        from slam_ann.io.config import CarmenOptions, InputConfig
        from slam_ann.io.open import open_log

        return open_log(path, InputConfig(carmen=CarmenOptions(**family.options)))
    if family.reader == "map":
        from slam_ann.io.map_server import read_map

        return read_map(path)
    if family.reader == "calibration":
        from slam_ann.io.calibration import read_calibration_table

        return read_calibration_table(path)
    if family.reader == "spans":
        from slam_ann.io.calibration_import import read_spans

        return read_spans(path)
    if family.reader == "tum":
        from slam_ann.io.tum import read_tum

        return read_tum(path)
    from slam_ann.runtime import OnnxRangeCorrector

    return OnnxRangeCorrector.from_onnx(path)


def _finite(a: Any) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, dtype=np.float64))))


def check_scan_log(log: ScanLog) -> list[str]:
    """What breaks rule (a) for a ``ScanLog`` (an empty list: complete and valid)."""
    bad = []
    T, B = log.ranges.shape if log.ranges.ndim == 2 else (0, 0)
    if T < 1 or B < 1 or log.ranges.dtype != np.float32:
        bad.append(f"ranges {log.ranges.dtype} {log.ranges.shape}")
    elif not _finite(log.ranges) or (log.ranges < 0).any():
        bad.append("ranges not finite and >= 0")
    if log.angles.shape != (B,) or not _finite(log.angles):
        bad.append(f"angles {log.angles.shape} not finite: {log.angles[:4]}")
    if log.stamps.shape != (T,) or not _finite(log.stamps):
        bad.append(f"stamps {log.stamps.shape} not finite: {log.stamps[-3:]}")
    elif T > 1 and not (np.diff(log.stamps) > 0).all():
        bad.append("stamps do not increase")
    if log.odom.shape != (T, 3) or not _finite(log.odom):
        bad.append(f"odom {log.odom.shape} not finite")
    if log.gt_poses is not None and (log.gt_poses.shape != (T, 3) or not _finite(log.gt_poses)):
        bad.append("gt_poses not finite")
    if log.intensities is not None and (
        log.intensities.shape != (T, B) or not _finite(log.intensities)
    ):
        bad.append("intensities not finite")
    las = log.laser
    if not (
        math.isfinite(las.range_min)
        and las.range_min >= 0
        and las.range_max > max(las.range_min, 0.0)
        and _finite([las.time_increment, las.scan_time, *las.mount])
    ):
        bad.append(f"laser {las}")
    return bad


def check_map(m: OccupancyMap) -> list[str]:
    """Rule (a) for an ``OccupancyMap``."""
    occ, g = m.occupancy, m.grid
    bad = []
    if occ.dtype != np.float32 or occ.ndim != 2 or occ.shape != g.shape or min(occ.shape) < 1:
        bad.append(f"occupancy {occ.dtype} {occ.shape}, grid {g.shape}")
    known = occ[~np.isnan(occ)]
    if known.size and (known.min() < 0 or known.max() > 1):
        bad.append(f"occupancy outside [0, 1]: {known.min()}..{known.max()}")
    if not (math.isfinite(g.resolution) and g.resolution > 0) or not _finite(g.extent):
        bad.append(f"grid {g} extent {g.extent}")
    return bad


def check_calibration(t: CalibrationTable) -> list[str]:
    """Rule (a) for a ``CalibrationTable``."""
    cols = (t.true_distance, t.reading, t.beam_angle)
    bad = []
    if any(c.dtype != np.float64 or c.shape != (len(t),) for c in cols):
        bad.append("columns of different lengths")
    if not all(_finite(c) for c in cols):
        bad.append("non-finite values")
    if not isinstance(t.profile, str) or not isinstance(t.unit, int) or isinstance(t.unit, bool):
        bad.append(f"profile {t.profile!r} unit {t.unit!r}")
    return bad


def check_spans(result: tuple[np.ndarray, bool, np.ndarray]) -> list[str]:
    """Rule (a) for ``read_spans``' result."""
    spans, relative, lines = result
    if spans.ndim != 2 or spans.shape[1] != 3 or len(spans) < 1 or lines.shape != (len(spans),):
        return [f"spans {spans.shape}, lines {lines.shape}"]
    bad = []
    if not _finite(spans) or not (spans[:, 1] > spans[:, 0]).all() or not (spans[:, 2] > 0).all():
        bad.append(f"spans {spans.tolist()}")
    order = np.argsort(spans[:, 0])
    if (spans[order][1:, 0] < spans[order][:-1, 1]).any():
        bad.append("spans overlap")
    if lines[0] < 1 or not (np.diff(lines) > 0).all() or not isinstance(relative, bool):
        bad.append(f"lines {lines.tolist()}")
    return bad


def check_trajectory(t: Trajectory) -> list[str]:
    """Rule (a) for a ``Trajectory``."""
    if len(t) < 1 or t.poses.shape != (len(t), 3):
        return [f"stamps {t.stamps.shape}, poses {t.poses.shape}"]
    bad = []
    if not _finite(t.stamps) or not (np.diff(t.stamps) > 0).all():
        bad.append("stamps not finite and increasing")
    if not _finite(t.poses) or np.abs(t.poses[:, 2]).max() > math.pi:
        bad.append("poses not finite or yaw outside [-pi, pi]")
    return bad


def check_corrector(rc: Any) -> list[str]:
    """Rule (a) for an ``OnnxRangeCorrector``: it corrects a test scan to finite values."""
    bad = []
    lo, hi = rc.range_min, rc.range_max
    if not (0 <= lo < hi) or "reading" not in rc.features or rc.hidden < 1:
        bad.append(f"band [{lo}, {hi}], features {rc.features}, hidden {rc.hidden}")
        return bad
    scan = np.linspace(0.0, 6.0, 64, dtype=np.float32)
    scan[0] = 0.0
    angles = np.linspace(-np.pi, np.pi, 64)
    out = rc.correct(scan, angles=angles, intensities=np.full(64, 100.0))
    if out.shape != scan.shape or out.dtype != np.float32 or not _finite(out) or out[0] != 0.0:
        bad.append(f"correct() gave {out.dtype} {out.shape}: {out[:6]}")
    return bad


CHECKS: dict[str, Callable[[Any], list[str]]] = {
    "log": check_scan_log,
    "map": check_map,
    "calibration": check_calibration,
    "spans": check_spans,
    "tum": check_trajectory,
    "onnx": check_corrector,
}


# ---------------------------------------------------------------------------------------------
# One case: make, run, classify


@dataclass(frozen=True)
class Case:
    """A mutated input on disk: ``folder`` holds every file of it, ``input`` is what a reader
    gets, ``target`` the file that was mutated and ``mutation`` what was done to it."""

    family: Family
    seed: int
    folder: Path
    input: Path
    target: Path
    mutation: str

    @property
    def id(self) -> str:
        """``<family>-s<seed>``: the folder's name, which an error message must name."""
        return self.folder.name

    def describe(self) -> str:
        """Family, seed and mutation, and how to replay the case."""
        slow = " -m slow" if self.seed >= self.family.default else ""
        return (
            f"family {self.family.name}, seed {self.seed}, mutation {self.mutation!r} of "
            f"{self.target} (replay: pytest{slow} 'tests/fuzz/test_fuzz_boundary.py::test_reader["
            f"{self.family.name}-{self.seed}]')"
        )


def materialise(valid: Valid, folder: Path) -> dict[str, Path]:
    """Write ``valid`` under ``folder`` (``@ID@`` -> the folder's name); returns where each of
    its files went, by their corpus names."""
    files = {}
    for rel, data in valid.files.items():
        path = folder / rel.replace("@ID@", folder.name)
        files[rel] = path
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data.replace(b"@ID@", folder.name.encode()))
    files["input"] = folder / valid.input.replace("@ID@", folder.name)
    return files


def make_case(corpus: dict[str, Valid], family: Family, seed: int, root: Path) -> Case:
    """Write the valid input under ``root/<family>-s<seed>/`` with its target file mutated."""
    rng = random.Random(f"{family.name}:{seed}")
    folder = root / f"{family.name}-s{seed}"
    files = materialise(corpus[family.valid], folder)
    target = files[family.target]
    mutate = rng.choice(MUTATORS[rng.choice(family.mutations)])
    data, what = mutate(target.read_bytes(), rng)
    target.write_bytes(data)
    return Case(family, seed, folder, files["input"], target, f"{mutate.__name__}: {what}")


class CaseTimeout(BaseException):
    """Raised by the alarm in a case that runs too long (a ``BaseException``: no reader's
    ``except Exception`` may turn a hang into an error message)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Interrupt the block after ``seconds`` with ``CaseTimeout`` (main thread only)."""

    def expire(signum, frame):
        raise CaseTimeout

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def names_input(message: str, case: Case) -> bool:
    """Rule (b): the message names the case (its folder, or a file named after it)."""
    return case.id in message


def classify(case: Case) -> tuple[str, str]:
    """``("accepted" | "refused" | "failed", detail)`` for ``case`` (rules in the docstring)."""
    try:
        with time_limit(CASE_LIMIT_S):
            result = _read(case.family, case.input)
            bad = CHECKS[case.family.reader](result)
    except CaseTimeout:
        return "failed", f"no answer within {CASE_LIMIT_S} s (a hang)"
    except SlamAnnError as err:
        text = str(err)
        if "\n" in text or "\r" in text:
            return "failed", f"{type(err).__name__} of {text.count(chr(10)) + 1} lines: {text!r}"
        if not names_input(text, case):
            return "failed", f"{type(err).__name__} does not name the input: {text}"
        return "refused", f"{type(err).__name__}: {text}"
    except Exception as err:  # noqa: BLE001 - what escapes a reader is what this test finds
        return "failed", f"{type(err).__name__} escaped the reader: {err!r}"[:2000]
    if bad:
        return "failed", f"accepted an invalid {type(result).__name__}: {'; '.join(bad)}"
    return "accepted", type(result).__name__


def _params() -> list:
    out = []
    for name, fam in FAMILIES.items():
        out += [pytest.param(name, s, id=f"{name}-{s}") for s in range(fam.default)]
        out += [
            pytest.param(name, s, id=f"{name}-{s}", marks=pytest.mark.slow)
            for s in range(fam.default, fam.default + SLOW_CASES)
        ]
    return out


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Valid]:
    """The valid inputs every case starts from; each is checked to read as valid first."""
    return build_corpus(tmp_path_factory.mktemp("fuzz-valid"))


@pytest.mark.parametrize(("family", "seed"), _params())
def test_reader(family: str, seed: int, corpus: dict[str, Valid], tmp_path: Path):
    case = make_case(corpus, FAMILIES[family], seed, tmp_path)
    kind, detail = classify(case)
    assert kind != "failed", f"{detail}\n{case.describe()}"
    shutil.rmtree(case.folder)  # a failing case keeps its files for replay


@pytest.mark.parametrize("family", list(FAMILIES))
def test_valid_inputs_are_accepted(family: str, corpus: dict[str, Valid], tmp_path: Path):
    """Every family's unmutated input reads as valid: a refusal found by the fuzzer is then the
    mutation's doing."""
    fam = FAMILIES[family]
    result = _read(fam, materialise(corpus[fam.valid], tmp_path / f"{family}-valid")["input"])
    assert CHECKS[fam.reader](result) == []


def test_mutations_are_deterministic(corpus: dict[str, Valid], tmp_path: Path):
    """The same family and seed give the same bytes and the same description (replayable)."""
    for name in ("carmen", "ros2-db3", "map-yaml", "onnx"):
        a = make_case(corpus, FAMILIES[name], 3, tmp_path / "a")
        b = make_case(corpus, FAMILIES[name], 3, tmp_path / "b")
        assert a.mutation == b.mutation and a.target.read_bytes() == b.target.read_bytes()


# ---------------------------------------------------------------------------------------------
# A sample through the console commands (subprocesses: the installed entry points)

BIN = Path(sys.executable).parent
#: (family, seed, command): a few cases in the default run; more under -m slow.
CLI_DEFAULT = [
    ("ros2-db3", 0, "slam"),
    ("ros1", 1, "slam"),
    ("ros2-mcap", 2, "slam"),
    ("carmen-odom", 3, "slam"),
    ("onnx", 4, "slam-corrector"),
    ("map-yaml", 5, "groundtruth-world"),
    ("tum", 6, "groundtruth-poses"),
]
CLI_SLOW = [
    (fam, seed, cmd)
    for fam, _, cmd in CLI_DEFAULT + [("carmen-gz", 0, "slam"), ("map-pgm", 0, "groundtruth-world")]
    for seed in range(100, 102)
]
OUTPUTS = {
    "slam": ("map.yaml", "map.pgm", "trajectory.tum", "slam.json"),
    "groundtruth": ("gt_map.yaml", "gt_map.pgm", "groundtruth.json"),
}


def _command(case: Case, cmd: str, corpus_bag: Path, out: Path) -> list[str]:
    common = [f"out={out}", "progress=false"]
    if cmd == "slam":
        extra = ["input_opts.carmen.odometry=odom"] if case.family.options else []
        return ["slam-ann-slam", f"input={case.input}", "slam.particles=2", "tensorboard=false",
                *common, *extra]  # fmt: skip
    if cmd == "slam-corrector":
        return ["slam-ann-slam", f"input={corpus_bag}", f"corrector={case.input}",
                "slam.particles=2", "tensorboard=false", *common]  # fmt: skip
    if cmd == "groundtruth-world":
        return ["slam-ann-groundtruth", "method=world", f"world={case.input}", *common]
    return ["slam-ann-groundtruth", "method=poses", f"input={corpus_bag}",
            f"poses={case.input}", *common]  # fmt: skip


def _cli_params() -> list:
    out = [pytest.param(*c, id=f"{c[2]}-{c[0]}-{c[1]}") for c in CLI_DEFAULT]
    out += [pytest.param(*c, id=f"{c[2]}-{c[0]}-{c[1]}", marks=pytest.mark.slow) for c in CLI_SLOW]
    return out


@pytest.mark.parametrize(("family", "seed", "cmd"), _cli_params())
def test_console_command(family: str, seed: int, cmd: str, corpus: dict[str, Valid], tmp_path):
    case = make_case(corpus, FAMILIES[family], seed, tmp_path)
    valid_bag = materialise(corpus["ros2"], tmp_path / "valid-bag")["input"]
    out = tmp_path / "out"
    script, *args = _command(case, cmd, valid_bag, out)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env.pop("HYDRA_FULL_ERROR", None)
    try:
        r = subprocess.run(
            [str(BIN / script), *args],
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp_path,
            timeout=CLI_LIMIT_S,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{script} gave no answer within {CLI_LIMIT_S} s\n{case.describe()}")
    where = f"{script} status {r.returncode}\n{case.describe()}\nstderr: {r.stderr[-3000:]}"
    assert "Traceback" not in r.stdout + r.stderr, where
    if r.returncode == 0:
        for name in OUTPUTS[script.removeprefix("slam-ann-")]:
            assert (out / name).is_file() and (out / name).stat().st_size > 0, where
        from slam_ann.io.map_server import read_map

        assert check_map(read_map(out / OUTPUTS[script.removeprefix("slam-ann-")][0])) == []
        return
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1 and lines and lines[-1].startswith("error:"), where
    assert names_input(lines[-1], case), where
    assert "verbose=true shows the traceback" not in lines[-1], where  # an unexpected exception
