"""Atomic file writes: write to a temporary name in the same folder, then rename."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from slam_ann.errors import SlamAnnError


class OutputError(SlamAnnError, OSError):
    """An output cannot be written where it was asked for (permissions, a file in the way of a
    folder, a read-only or full disk). The message names the output and the cause."""


def _output_error(final: Path, err: OSError) -> OutputError:
    where = err.filename or final.parent
    return OutputError(f"{final}: cannot write here: {err.strerror or err} ({where})")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` only if the block succeeds.

    Works for files and for folders (a ROS 2 bag is a folder). On error the temporary is removed,
    so nothing half-written is left behind. A folder being replaced is first renamed aside and
    only deleted once the new one is in place, so an interruption never leaves neither. A folder
    that cannot be created or written raises ``OutputError`` naming ``path``, before the block.
    """
    final = Path(path)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{final.name}.", suffix=suffix + ".tmp", dir=final.parent
        )
    except OSError as err:
        raise _output_error(final, err) from err
    os.close(fd)
    tmp = Path(tmp_name)
    tmp.unlink()  # callers create it (as a file or a folder) themselves
    try:
        yield tmp
        try:
            replace_path(tmp, final)
        except OSError as err:
            raise _output_error(final, err) from err
    finally:
        _remove(tmp)


def replace_path(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Rename ``src`` onto ``dst`` (a file or a folder). A folder at ``dst`` is renamed aside
    first and removed after ``src`` took its place; if that rename fails, it is put back."""
    src, dst = Path(src), Path(dst)
    if not (dst.is_dir() and not dst.is_symlink()):
        os.replace(src, dst)
        return
    # os.replace cannot put a folder over a non-empty folder: move the old one aside first.
    aside = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".old", dir=dst.parent))
    aside.rmdir()
    os.replace(dst, aside)
    try:
        os.replace(src, dst)
    except BaseException:
        os.replace(aside, dst)
        raise
    shutil.rmtree(aside, ignore_errors=True)


def _nearest_existing(path: Path) -> Path:
    probe = path
    while not (probe.exists() or probe.is_symlink()) and probe != probe.parent:
        probe = probe.parent
    return probe


def check_output_folder(path: str | os.PathLike, key: str = "out") -> Path:
    """Raise ``OutputError`` (naming ``key``) unless ``path`` is a folder this process can write
    into, or one it can create (its nearest existing ancestor is a writable folder). Leaves
    nothing behind; returns ``path``."""
    target = Path(path).expanduser()
    probe = _nearest_existing(target.absolute())
    if probe == target.absolute() and not probe.is_dir():
        raise OutputError(f"{key}: exists and is not a folder ({target})")
    if not probe.is_dir():
        raise OutputError(f"{key}: cannot create the folder: {probe} is a file ({target})")
    # A real create-and-remove: os.access says yes to root on a read-only mount, knows no ACLs.
    try:
        fd, name = tempfile.mkstemp(prefix=".slam-ann-probe-", dir=probe)
    except OSError as err:
        raise OutputError(
            f"{key}: cannot write into {probe}: {err.strerror or err} ({target})"
        ) from None
    os.close(fd)
    os.unlink(name)
    return target


def check_output_file(path: str | os.PathLike, key: str = "out") -> Path:
    """Raise ``OutputError`` unless ``path`` can be written as a file: not an existing folder,
    and its folder writable or creatable (``check_output_folder``). Leaves nothing behind."""
    target = Path(path).expanduser()
    if target.is_dir():
        raise OutputError(f"{key}: is a folder, not a file ({target})")
    if target.name in ("", ".", ".."):
        raise OutputError(f"{key}: not a file name ({target})")
    check_output_folder(target.absolute().parent, key)
    return target


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)
