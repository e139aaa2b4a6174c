"""Python's cyclic garbage collector, paused over what a long run keeps alive.

A filter run allocates many short-lived objects, and each of the collector's full passes walks
every tracked object, torch's and Hydra's modules included (on MIT CSAIL those passes were ~2 %
of the whole ``slam-ann-slam`` process's CPU). Freezing moves what is alive at the start into a
generation the collector skips; unfreezing at the end makes it collectable again, so a process
that runs several jobs (a Hydra multirun, a sweep) keeps nothing frozen from one to the next.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def frozen_survivors() -> Iterator[None]:
    """Collect garbage, freeze what survives for the ``with`` block, unfreeze after (also on an
    error)."""
    gc.collect()  # garbage now is not frozen with the live objects
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
