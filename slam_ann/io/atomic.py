"""Atomic file writes: write to a temporary name in the same folder, then rename.

Durable as well as atomic: the temporary's data are flushed to disk (``fsync``) before the
rename, and the folder holding the new name after it, so that a power cut leaves the old file or
the complete new one, never a renamed empty or half-flushed one (ext4 and XFS may commit a rename
before the data it points to).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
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
    The temporary (every file in it, for a folder) is fsynced before the rename and the parent
    folder after it (``fsync_tree``, ``fsync_dir``).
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
            fsync_tree(tmp)
            replace_path(tmp, final)
            fsync_dir(final.parent)
        except OSError as err:
            raise _output_error(final, err) from err
    finally:
        _remove(tmp)


def fsync_tree(path: str | os.PathLike) -> None:
    """Flush ``path`` to disk: a file's data, or every file under a folder and the folders
    themselves (symbolic links are not followed). A missing ``path`` is left alone."""
    path = Path(path)
    if path.is_symlink():
        return
    if path.is_file():
        _fsync_file(path)
        return
    if not path.is_dir():
        return
    for root, _, files in os.walk(path):
        for name in files:
            f = os.path.join(root, name)
            if not os.path.islink(f):
                _fsync_file(f)
        fsync_dir(root)


def _fsync_file(path: str | os.PathLike) -> None:
    # Windows' fsync (_commit) needs a handle open for writing; POSIX flushes any descriptor.
    flags = (os.O_RDWR | getattr(os, "O_BINARY", 0)) if os.name == "nt" else os.O_RDONLY
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: str | os.PathLike) -> None:
    """Flush the entries of folder ``path`` (a rename into it, a new file) to disk (POSIX).
    Skipped silently where a folder cannot be opened (Windows) or a file system refuses to fsync
    one; any other failure (an I/O error) raises ``OSError``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
    finally:
        os.close(fd)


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


#: The names ``atomic_path`` and ``replace_path`` give their temporaries: ``.<name>.<8 random
#: characters of mkstemp/mkdtemp><suffix>.tmp`` and ``.<name>.<8 random>.old``.
LEFTOVER = re.compile(r"^\..+\.[a-z0-9_]{8}(.*\.tmp|\.old)$")


def remove_leftovers(root: str | os.PathLike) -> list[Path]:
    """Remove the temporaries a killed process left under ``root`` (names as ``LEFTOVER``).

    An interrupt removes its temporary itself (``atomic_path``'s ``finally``); SIGKILL or a
    power cut cannot, and leaves it beside the final name, which it never is: nothing reads
    it, but a partly written bag can be large. Call it only where no other process writes
    (an app's own run folder, before its work starts). Returns what was removed."""
    removed: list[Path] = []
    for folder, dirs, files in os.walk(root):
        for name in [*files, *dirs]:
            if LEFTOVER.match(name):
                path = Path(folder, name)
                _remove(path)
                removed.append(path)
        dirs[:] = [d for d in dirs if not LEFTOVER.match(d)]
    return removed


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
