"""Bag-to-bag scan correction: a copy of a ROS 1 or ROS 2 bag with every scan corrected.

Any ROS SLAM (gmapping, slam_toolbox, cartographer) can then replay corrected scans. The copy
streams message by message (``rosbags``): a non-scan message is written as the raw bytes it was
read as, untouched; a scan (``sensor_msgs/msg/LaserScan`` on ``scan_topic``) is deserialised,
its ``ranges`` replaced by ``corrector.correct(ranges)``, and serialised again, every other field
(header, angles, intensities, ...) as it was. Receive timestamps, connection metadata (ROS 1
callerid, latching and message definitions; ROS 2 QoS profiles, serialisation format and type
hashes), the format (ROS 1 -> ROS 1, ROS 2 -> ROS 2), the ROS 2 storage (sqlite3 / mcap),
metadata version and compression and its ``custom_data`` are kept. Optionally the original
scans are kept on ``raw_topic``. The output is written under a temporary name and renamed at the
end: a failure leaves nothing at ``output``.

Memory does not grow with the bag's payload; what does grow is the index ``rosbags`` keeps
per message for a ROS 1 bag (the reader's, ~100 B a message; the writer's we compact as
chunks are flushed).

NaN / inf readings (ROS REP 117: +inf no return, -inf too close, NaN erroneous) are kept as
they were by default (``nonfinite="keep"``): a ROS consumer reads their meaning;
``nonfinite="invalid"`` writes what ``OnnxRangeCorrector.correct`` returns for them (0.0).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from slam_ann.errors import ConfigError, DataError, LogFormatError, ShapeError, SlamAnnError
from slam_ann.io.atomic import OutputError, atomic_path, check_output_file, check_output_folder
from slam_ann.io.bag_common import (
    CUSTOM_DATA_PREFIX,
    bag_format,
    check_scan_topic,
    open_reader,
    rename_storage_files,
)
from slam_ann.io.rosbags_compat import Ros1IndexCompactor, reader_custom_data

NONFINITE_POLICIES = ("keep", "invalid")
#: Messages between two progress callbacks.
PROGRESS_EVERY = 200


class BagWriteError(SlamAnnError, OSError):
    """Writing the output bag failed (disk full, permissions, a rosbags writer error)."""


class ScanCorrector(Protocol):
    """What ``correct_bag`` needs: ``slam_ann.runtime.OnnxRangeCorrector`` is one."""

    def correct(
        self,
        ranges: np.ndarray,
        angles: np.ndarray | None = None,
        intensities: np.ndarray | None = None,
    ) -> np.ndarray:
        """``(B,)`` float32 m -> ``(B,)`` corrected."""


@dataclass(frozen=True)
class BagRewriteResult:
    """What ``correct_bag`` did: ``messages`` copied in all (raw copies on ``raw_topic``
    excluded), ``scans`` corrected, ``readings_changed`` (beams whose value changed),
    ``raw_kept`` (scans also written to ``raw_topic``), ``seconds`` of wall time."""

    input: Path
    output: Path
    format: str
    storage: str | None
    scan_topic: str
    messages: int
    scans: int
    readings_changed: int
    raw_kept: int
    seconds: float

    @property
    def scans_per_s(self) -> float:
        """Throughput: scans corrected per wall-clock second."""
        return self.scans / self.seconds if self.seconds > 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        """Plain types (JSON friendly)."""
        d = dataclasses.asdict(self)
        d["input"], d["output"] = str(self.input), str(self.output)
        d["scans_per_s"] = self.scans_per_s
        return d


def _ros2_layout(path: Path) -> dict[str, Any]:
    # storage plugin, metadata version and compression of a ROS 2 bag (folder or bare file)
    if not path.is_dir():
        return {"storage": "mcap" if path.suffix == ".mcap" else "sqlite3", "version": 8}
    import yaml

    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        "storage": str(meta.get("storage_identifier", "sqlite3")),
        "version": int(meta.get("version", 8)),
        "compression_mode": (meta.get("compression_mode") or "").lower(),
        "compression_format": (meta.get("compression_format") or "").lower(),
    }


def _check_paths(
    input: Path, output: Path, fmt: str, overwrite: bool, keep_raw: bool, scan: str, raw: str
) -> None:
    if output.resolve() == input.resolve():
        raise ConfigError(f"output must differ from input ({input})")
    if (output.exists() or output.is_symlink()) and not overwrite:
        raise ConfigError(f"{output} exists; pass overwrite=true to replace it")
    if fmt == "ros1" and output.suffix != ".bag":
        raise ConfigError(f"{input} is a ROS 1 bag: output must be a .bag file, got {output}")
    if fmt == "ros2" and output.suffix in (".bag", ".db3", ".mcap"):
        raise ConfigError(
            f"{input} is a ROS 2 bag: output must be a bag folder (no .bag/.db3/.mcap suffix), "
            f"got {output}"
        )
    if keep_raw and raw == scan:
        raise ConfigError(f"raw_topic must differ from scan_topic ({scan})")
    # Before the input is even opened: an unwritable place is the output's fault, said so.
    if fmt == "ros2":  # a bag folder: replaced whole when it exists (overwrite checked above)
        if output.exists() and not output.is_dir():
            raise OutputError(f"output: is a file, not a bag folder ({output})")
        check_output_folder(output.absolute().parent, "output")
    else:
        check_output_file(output, "output")


def correct_bag(
    input: str | os.PathLike,
    output: str | os.PathLike,
    corrector: ScanCorrector,
    *,
    scan_topic: str = "/scan",
    keep_raw: bool = False,
    raw_topic: str = "/scan_raw",
    overwrite: bool = False,
    nonfinite: str = "keep",
    provenance: Mapping[str, Any] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> BagRewriteResult:
    """Copy the bag ``input`` to ``output`` with every scan on ``scan_topic`` corrected.

    ``corrector.correct(ranges (B,), angles=(B,), intensities=(B,) or None)`` gives each scan's
    new ranges (float32 m; angles are ``angle_min + b * angle_increment``). ``keep_raw`` also
    writes the original scans on ``raw_topic``. ``overwrite`` replaces an existing ``output``.
    ``nonfinite``: ``"keep"`` (NaN/inf readings stay as they were) or ``"invalid"`` (they get the
    corrector's value, 0.0). ``provenance`` goes into the ROS 2 ``custom_data`` as
    ``slam_ann.corrected`` (JSON). ``on_progress(done, total)`` is called every
    ``PROGRESS_EVERY`` messages and at the end. ROS 1 in, ROS 1 out (``.bag``); ROS 2 in, a ROS 2
    bag folder out. Raises ``ConfigError`` (options, paths), ``LogFormatError`` (bag, scans).
    """
    if nonfinite not in NONFINITE_POLICIES:
        raise ConfigError(f"nonfinite must be one of {list(NONFINITE_POLICIES)}, got {nonfinite!r}")
    input, output = Path(input), Path(output)
    fmt = bag_format(input)
    _check_paths(input, output, fmt, overwrite, keep_raw, scan_topic, raw_topic)
    t0 = time.perf_counter()
    with open_reader(input) as reader:
        available = {c.topic: c.msgtype for c in reader.connections}
        check_scan_topic(input, available, scan_topic)
        if keep_raw and raw_topic in available:
            raise ConfigError(
                f"{input}: raw_topic {raw_topic} is already in the bag; choose another raw_topic"
            )
        layout = _ros2_layout(input) if fmt == "ros2" else {"storage": None}
        total = int(reader.message_count)
        job = _Job(output, scan_topic, keep_raw, raw_topic, nonfinite, on_progress, total)
        with (
            atomic_path(output, suffix=".bag" if fmt == "ros1" else "") as tmp,
            _writing(output),
        ):
            if fmt == "ros1":
                counts = _rewrite_ros1(reader, tmp, job, corrector)
            else:
                custom = reader_custom_data(reader)
                custom[f"{CUSTOM_DATA_PREFIX}corrected"] = json.dumps(
                    {
                        "scan_topic": scan_topic,
                        "raw_topic": raw_topic if keep_raw else None,
                        "nonfinite": nonfinite,
                        **dict(provenance or {}),
                    },
                    default=str,
                )
                counts = _rewrite_ros2(reader, tmp, job, corrector, layout, custom)
                rename_storage_files(tmp, output.name)
    if on_progress is not None:
        on_progress(counts["messages"], total)
    return BagRewriteResult(
        input=input,
        output=output,
        format=fmt,
        storage=layout["storage"],
        scan_topic=scan_topic,
        messages=counts["messages"],
        scans=counts["scans"],
        readings_changed=counts["changed"],
        raw_kept=counts["raw"],
        seconds=time.perf_counter() - t0,
    )


@dataclass(frozen=True)
class _Job:
    output: Path
    scan_topic: str
    keep_raw: bool
    raw_topic: str
    nonfinite: str
    on_progress: Callable[[int, int], None] | None
    total: int


class _ScanFixer:
    """Deserialise, correct and re-serialise one scan (angles cached per scan geometry)."""

    def __init__(self, reader, serialize, corrector, job: _Job, source) -> None:
        self.reader, self.serialize, self.corrector = reader, serialize, corrector
        self.scan_topic, self.keep_nonfinite = job.scan_topic, job.nonfinite == "keep"
        self.source = source
        self.angles: dict[tuple[float, float, int], np.ndarray] = {}
        self.topics: set[int] = set()  # ids of the scan topic's connections
        self.scans = 0
        self.changed = 0

    def __call__(self, raw: bytes, msgtype: str) -> bytes:
        try:
            msg = self.reader.deserialize(raw, msgtype)
            ranges = np.asarray(msg.ranges, dtype=np.float32)
        except Exception as err:
            raise LogFormatError(
                f"{self.source}: topic {self.scan_topic}: scan {self.scans}: cannot decode the "
                f"{msgtype} message ({type(err).__name__}: {' '.join(str(err).split())}); the "
                "bag may be corrupt"
            ) from err
        B = len(ranges)
        key = (float(msg.angle_min), float(msg.angle_increment), B)
        angles = self.angles.get(key)
        if angles is None:
            angles = key[0] + key[1] * np.arange(B, dtype=np.float64)
            self.angles = {key: angles}  # a bag has one scan geometry; keep only the latest
        intens = np.asarray(msg.intensities, dtype=np.float32)
        try:
            fixed = self.corrector.correct(
                ranges, angles=angles, intensities=intens if len(intens) == B else None
            )
        except ShapeError as err:
            raise LogFormatError(
                f"{self.source}: topic {self.scan_topic}: scan {self.scans}: {err}"
            ) from None
        except SlamAnnError:
            raise
        except Exception as err:
            # Not a bag problem: keep it from being reported as a corrupt input bag.
            raise DataError(
                f"{self.source}: topic {self.scan_topic}: the corrector failed on scan "
                f"{self.scans} ({type(err).__name__}: {err})"
            ) from err
        fixed = np.asarray(fixed, dtype=np.float32)
        if fixed.shape != ranges.shape:
            raise ShapeError(
                f"corrector returned shape {fixed.shape} for a scan of shape {ranges.shape}"
            )
        if self.keep_nonfinite:
            fixed = np.where(np.isfinite(ranges), fixed, ranges)
        self.scans += 1
        self.changed += int(np.count_nonzero(fixed.view(np.uint32) != ranges.view(np.uint32)))
        return self.serialize(dataclasses.replace(msg, ranges=fixed), msgtype)


def _read_messages(reader, source):
    # The input side of the copy loop: a failure to read is the input bag's, named as such.
    it = iter(reader.messages())
    n = 0
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except SlamAnnError:
            raise
        except Exception as err:
            raise LogFormatError(
                f"{source}: cannot read message {n} ({type(err).__name__}: "
                f"{' '.join(str(err).split())}); the bag may be truncated or corrupt"
            ) from err
        n += 1
        yield item


@contextlib.contextmanager
def _writing(output: Path) -> Iterator[None]:
    # Any error inside that is not already a slam-ann error is the output's: every input
    # failure has been named by then (_read_messages, _ScanFixer).
    try:
        yield
    except SlamAnnError:
        raise
    except Exception as err:
        raise BagWriteError(
            f"{output}: cannot write bag ({type(err).__name__}: {' '.join(str(err).split())})"
        ) from err


def _copy_messages(reader, writer, outs, raws, fix, job: _Job, after_write=None):
    """The one loop: every message in bag order, raw bytes out unless it is a scan."""
    n = raw_n = 0
    for conn, ts, raw in _read_messages(reader, fix.source):
        try:
            if conn.id in fix.topics:
                data = fix(raw, conn.msgtype)
                if conn.id in raws:
                    writer.write(raws[conn.id], ts, raw)
                    raw_n += 1
                writer.write(outs[conn.id], ts, data)
            else:
                writer.write(outs[conn.id], ts, raw)
        except SlamAnnError:
            raise
        except Exception as err:
            # Not the input's fault: keep a write failure from being reported as a corrupt bag.
            raise BagWriteError(
                f"{job.output}: cannot write bag ({type(err).__name__}: {err})"
            ) from err
        n += 1
        if after_write is not None:
            after_write()
        if job.on_progress is not None and n % PROGRESS_EVERY == 0:
            job.on_progress(n, job.total)
    return {"messages": n, "scans": fix.scans, "changed": fix.changed, "raw": raw_n}


def _rewrite_ros1(reader, tmp: Path, job: _Job, corrector) -> dict[str, int]:
    from rosbags.rosbag1 import Writer

    fix = _ScanFixer(reader, reader.typestore.serialize_ros1, corrector, job, reader.paths[0])
    with Writer(tmp) as writer:
        outs, raws = {}, {}
        for conn in reader.connections:

            def add(topic, conn=conn):
                return writer.add_connection(
                    topic,
                    conn.msgtype,
                    msgdef=conn.msgdef.data,
                    md5sum=conn.digest,
                    callerid=getattr(conn.ext, "callerid", None),
                    latching=getattr(conn.ext, "latching", None),
                )

            outs[conn.id] = add(conn.topic)
            if conn.topic == job.scan_topic:
                fix.topics.add(conn.id)
                if job.keep_raw:
                    raws[conn.id] = add(job.raw_topic)
        index = Ros1IndexCompactor(writer)
        return _copy_messages(reader, writer, outs, raws, fix, job, index.compact)


def _rewrite_ros2(reader, tmp: Path, job: _Job, corrector, layout, custom) -> dict[str, int]:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    store = reader.typestore
    fix = _ScanFixer(reader, store.serialize_cdr, corrector, job, reader.paths[0])
    plugin = StoragePlugin.MCAP if layout["storage"] == "mcap" else StoragePlugin.SQLITE3
    # rosbags writes metadata versions 8 and 9: keep the input's (Humble reads 8, Jazzy 9).
    version = 9 if layout["version"] >= 9 else 8
    writer = Writer(tmp, version=version, storage_plugin=plugin)
    mode = layout.get("compression_mode")
    if mode in ("file", "message") and layout.get("compression_format") == "zstd":
        writer.set_compression(CompressionMode[mode.upper()], CompressionFormat.ZSTD)
    for key, value in custom.items():
        writer.set_custom_data(key, value)
    with writer:
        outs, raws = {}, {}
        for conn in reader.connections:
            has_def = bool(conn.msgdef.data) and bool(conn.digest)

            def add(topic, conn=conn, has_def=has_def):
                return writer.add_connection(
                    topic,
                    conn.msgtype,
                    typestore=None if has_def else store,
                    msgdef=conn.msgdef.data if has_def else None,
                    rihs01=conn.digest if has_def else None,
                    serialization_format=getattr(conn.ext, "serialization_format", "cdr"),
                    offered_qos_profiles=getattr(conn.ext, "offered_qos_profiles", ()),
                )

            outs[conn.id] = add(conn.topic)
            if conn.topic == job.scan_topic:
                fix.topics.add(conn.id)
                if job.keep_raw:
                    raws[conn.id] = add(job.raw_topic)
        return _copy_messages(reader, writer, outs, raws, fix, job)
