"""TensorBoard logs: the one writer every command uses, ``torch.utils.tensorboard``.

Imported where a command writes its logs, never at an app's import, so a run with
``tensorboard=false`` does not load TensorBoard (its import costs little: docs/benchmarks.md).
Lightning's ``TensorBoardLogger`` (``slam-ann-train``) writes through the same class.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from slam_ann.errors import MissingDependencyError


@contextlib.contextmanager
def summary_writer(log_dir) -> Iterator[Any]:
    """A ``torch.utils.tensorboard.SummaryWriter`` on ``log_dir``, closed (flushed) on exit.
    Events go to the file as they are added (the writer's own thread flushes them), so a run
    that crashes leaves what it had logged."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as err:  # pragma: no cover - tensorboard is a declared dependency
        raise MissingDependencyError(
            f"TensorBoard logging needs `pip install tensorboard` ({err})"
        ) from None
    writer = SummaryWriter(log_dir=str(log_dir))
    try:
        yield writer
    finally:
        writer.close()
