"""What every Hydra app shares: schema registration, config -> dataclass, one-line errors."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from omegaconf import DictConfig, ListConfig, OmegaConf

from slam_ann.errors import SlamAnnError

T = TypeVar("T")
log = logging.getLogger("slam_ann")


def _allow_frozen_schemas() -> None:
    # Our schemas are frozen dataclasses (immutable once built); OmegaConf makes a node built from
    # a frozen dataclass read-only, so Hydra could not merge a group option into one that starts
    # out null (e.g. `world=corridor_loop` with its nested corridor parameters). Composition must
    # be able to write; immutability is restored when `to_object` builds the dataclasses.
    import omegaconf.dictconfig as dictconfig

    dictconfig.is_structured_config_frozen = lambda obj: False


_allow_frozen_schemas()


def _clear_readonly(node: Any) -> Any:
    # Frozen dataclasses become read-only nodes, which Hydra could not merge group options into.
    node._set_flag("readonly", None)
    if isinstance(node, DictConfig):
        for key in node.keys():
            _clear_readonly(node._get_node(key))
    elif isinstance(node, ListConfig):
        for i in range(len(node)):
            _clear_readonly(node._get_node(i))
    return node


def register_schema(name: str, schema: type, group: str | None = None) -> None:
    """Register a (frozen) dataclass as a structured-config schema in Hydra's ConfigStore.

    A primary config lists ``name`` first in its defaults, so a typo or a wrong type in any
    override fails at compose time; ``__post_init__`` checks run in ``to_object``.
    """
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(
        name=name, group=group, node=_clear_readonly(OmegaConf.structured(schema))
    )


def to_object(cfg: DictConfig) -> Any:
    """The composed config as its schema's dataclass instance (validation runs here)."""
    return OmegaConf.to_object(cfg)


def run_app(task: Callable[[DictConfig], T]) -> Callable[[DictConfig], T]:
    """Wrap a Hydra task so a ``SlamAnnError`` prints one line and exits with status 1."""

    @functools.wraps(task)
    def wrapped(cfg: DictConfig) -> T:
        try:
            return task(cfg)
        except SlamAnnError as err:
            print(f"error: {err}", file=sys.stderr)
            raise SystemExit(1) from None

    return wrapped


def progress(iterable=None, **kwargs):
    """A tqdm progress bar on stderr (``disable=None`` hides it when stderr is not a terminal)."""
    from tqdm.auto import tqdm

    kwargs.setdefault("dynamic_ncols", True)
    kwargs.setdefault("mininterval", 0.5)
    kwargs.setdefault("disable", None)  # no bars in log files and CI output
    return tqdm(iterable, **kwargs)
