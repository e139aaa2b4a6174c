"""The only place that touches ``rosbags`` attributes outside its documented API.

``rosbags`` has no public accessor for two things we need, so they are reached here, guarded (a
changed layout degrades to "nothing found" / "not compacted", never to an error), and the version
range they were checked against is pinned in ``pyproject.toml`` (``rosbags>=0.11.9,<0.12``; the
layout was read in 0.11.9's source). Everything else goes through the public API: ``AnyReader``
(``connections``, ``messages``, ``deserialize``, ``readers``, ``message_count``, ``paths``),
the ROS 1 / ROS 2 ``Writer`` (``add_connection``, ``write``, ``set_custom_data``,
``set_compression``) and the typestores.

* ROS 2 ``custom_data`` of a bag being read: ``rosbag2.Reader`` exposes ``duration``,
  ``ros_distro``, ``compression_mode`` ... but not ``custom_data``, which it keeps on
  ``Reader.storage.metadata.custom`` (``storage`` a ``DirectoryReader`` for a bag folder).
* The ROS 1 writer's per-chunk message index (``Writer.chunks[i].connections``: a list of
  ``(time, offset)`` per connection, kept until ``close``, which needs only their count).
"""

from __future__ import annotations

from typing import Any


def reader_custom_data(reader: Any) -> dict[str, str]:
    """The ROS 2 ``custom_data`` of an open ``AnyReader`` as ``{str: str}`` ({} for ROS 1)."""
    out: dict[str, str] = {}
    for r in getattr(reader, "readers", []):
        # rosbags 0.11: rosbag2.Reader.storage.metadata.custom (no public property)
        custom = getattr(getattr(getattr(r, "storage", None), "metadata", None), "custom", None)
        if custom:
            out.update({str(k): str(v) for k, v in custom.items()})
    return out


class Ros1IndexCompactor:
    """Compacts the per-message index of a ``rosbags`` ROS 1 writer once a chunk is flushed.

    The writer keeps ``(time, offset)`` of every message of every chunk until ``close``, which
    only needs their count; a ``range`` of the same length is a few bytes. Guarded: a writer
    without these internals is left alone."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.done = 0
        # rosbags 0.11: rosbag1.Writer.chunks, a list of WriteChunk(data, pos, start, end,
        # connections); pos != -1 once the chunk is written out
        self.ok = isinstance(getattr(writer, "chunks", None), list)

    def compact(self) -> None:
        """Replace the index lists of every flushed chunk (all but the open last one)."""
        if not self.ok or len(self.writer.chunks) - 1 <= self.done:
            return
        chunks = self.writer.chunks
        for chunk in chunks[self.done : len(chunks) - 1]:
            conns = getattr(chunk, "connections", None)
            if getattr(chunk, "pos", -1) != -1 and isinstance(conns, dict):
                chunk.connections = {cid: range(len(items)) for cid, items in conns.items()}
        self.done = max(self.done, len(chunks) - 1)
