"""frozen_survivors: the collector skips what was alive at the start, and only inside the block."""

from __future__ import annotations

import gc

import pytest

from slam_ann.gc_scope import frozen_survivors


class _Cycle:
    def __init__(self):
        self.me = self


def test_freezes_survivors_inside_and_unfreezes_after():
    before = gc.get_freeze_count()
    with frozen_survivors():
        assert gc.get_freeze_count() > before
    assert gc.get_freeze_count() == before


def test_unfreezes_on_an_error():
    before = gc.get_freeze_count()
    with pytest.raises(RuntimeError), frozen_survivors():
        raise RuntimeError("boom")
    assert gc.get_freeze_count() == before


def test_garbage_from_before_is_collected_not_frozen():
    # A cycle that is garbage when the block starts must not be kept alive by the freeze.
    import weakref

    obj = _Cycle()
    ref = weakref.ref(obj)
    del obj
    with frozen_survivors():
        assert ref() is None
