"""A small TensorBoard event-file writer: scalars and grayscale images, nothing imported.

``slam-ann-slam`` logs a few thousand per-scan scalars and one map image per trial. Through
``torch.utils.tensorboard`` that costs about a second of CPU per run (its import pulls in the
TensorFlow stub, protobuf and, where installed, boto3; then one protobuf message and one queue
hand-off per scalar), a few percent of a whole MIT CSAIL run. This writer encodes the same records
directly, so the SLAM command never imports TensorBoard.

The format, as TensorBoard reads it:

- the file is a sequence of TFRecords: ``length`` (uint64 LE), ``masked_crc32c(length)`` (uint32
  LE), ``data``, ``masked_crc32c(data)``; CRC-32C (Castagnoli), masked as
  ``((crc >> 15) | (crc << 17)) + 0xA282EAD8``;
- each ``data`` is an ``Event`` protobuf message: ``wall_time`` (field 1, double), ``step``
  (field 2, int64), then ``file_version`` (field 3, string; the first record, ``brain.Event:2``)
  or ``summary`` (field 5): ``Summary.value`` (field 1, repeated) of ``Value`` with ``tag``
  (field 1), ``simple_value`` (field 2, float) or ``image`` (field 4: ``height`` 1, ``width`` 2,
  ``colorspace`` 3, ``encoded_image_string`` 4 as PNG).

``tests/unit/io/test_tensorboard_events.py`` reads the files back with TensorBoard's own reader.
"""

from __future__ import annotations

import io
import os
import socket
import struct
import time
from pathlib import Path

import numpy as np

from slam_ann.io.atomic import atomic_path

_CRC32C_POLY = 0x82F63B78  # Castagnoli polynomial, bit-reversed
_MASK_DELTA = 0xA282EAD8
_GRAYSCALE = 1  # Summary.Image.colorspace


def _crc_table() -> list[int]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ _CRC32C_POLY if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of ``data`` (check value: ``crc32c(b"123456789") == 0xE3069283``)."""
    crc = 0xFFFFFFFF
    table = _TABLE
    for b in data:
        crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """The masked CRC TFRecord stores (so a CRC of CRCs is not a CRC)."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    out = bytearray()
    n &= (1 << 64) - 1  # int64 fields: two's complement, as protobuf encodes negatives
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(number: int, payload: bytes) -> bytes:
    """A length-delimited field (wire type 2)."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _field_varint(number: int, value: int) -> bytes:
    return _varint(number << 3) + _varint(value)


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    return b"\x09" + struct.pack("<d", wall_time) + _field_varint(2, step) + body


def _record(data: bytes) -> bytes:
    header = struct.pack("<Q", len(data))
    return (
        header
        + struct.pack("<I", masked_crc32c(header))
        + data
        + struct.pack("<I", masked_crc32c(data))
    )


def _png(pixels: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(pixels, mode="L").save(buf, format="PNG")
    return buf.getvalue()


class EventWriter:
    """Collects scalars and images, then writes one event file into ``log_dir`` on ``close``
    (to a temporary name, then renamed: a failed run leaves no half file)."""

    def __init__(self, log_dir: str | Path):
        self.log_dir = Path(log_dir)
        self._records: list[bytes] = [
            _record(_event(time.time(), 0, _field_bytes(3, b"brain.Event:2")))
        ]

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        """One scalar ``value`` under ``tag`` at ``step``."""
        val = _field_bytes(1, tag.encode()) + b"\x15" + struct.pack("<f", float(value))
        self._records.append(
            _record(_event(time.time(), int(step), _field_bytes(5, _field_bytes(1, val))))
        )

    def add_gray_image(self, tag: str, pixels: np.ndarray, step: int) -> None:
        """A grayscale image ``pixels (H, W)`` uint8, row 0 at the top."""
        pixels = np.ascontiguousarray(pixels, dtype=np.uint8)
        if pixels.ndim != 2:
            raise ValueError(f"{tag}: a grayscale image is (H, W), got {pixels.shape}")
        h, w = pixels.shape
        img = (
            _field_varint(1, h)
            + _field_varint(2, w)
            + _field_varint(3, _GRAYSCALE)
            + _field_bytes(4, _png(pixels))
        )
        val = _field_bytes(1, tag.encode()) + _field_bytes(4, img)
        self._records.append(
            _record(_event(time.time(), int(step), _field_bytes(5, _field_bytes(1, val))))
        )

    def close(self) -> Path:
        """Write the event file; returns its path."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}.{os.getpid()}"
        path = self.log_dir / name
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(b"".join(self._records))
        self._records = []
        return path
