"""The shipped GMapping parameter sets (``configs/slam/*.yaml``) without Hydra.

``slam_config("gmapping_carmen")`` reads the YAML, follows its ``defaults`` list within the
``slam`` group (as Hydra composes it) and returns the validated ``GMappingConfig``; the Hydra apps
compose the same files, so benchmarks, tests and the apps share one source of values.
"""

from __future__ import annotations

from importlib import resources
from typing import Any

import yaml
from omegaconf import OmegaConf

from slam_ann.errors import ConfigError
from slam_ann.rbpf.config import GMappingConfig


def _values(name: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    if name in seen:
        raise ConfigError(f"configs/slam/{name}.yaml: defaults form a cycle {list(seen)}")
    path = resources.files("slam_ann_configs").joinpath("slam", f"{name}.yaml")
    if not path.is_file():
        raise ConfigError(f"no slam config {name!r} (configs/slam/{name}.yaml)")
    doc = yaml.safe_load(path.read_text()) or {}
    defaults = doc.pop("defaults", ["_self_"])
    merged: dict[str, Any] = {}
    for entry in defaults:
        if entry == "_self_":
            merged.update(doc)
        else:
            merged.update(_values(str(entry), (*seen, name)))
    if "_self_" not in defaults:
        merged.update(doc)
    return merged


def slam_config(name: str = "gmapping", **overrides: Any) -> GMappingConfig:
    """The named parameter set with ``overrides`` (GMapping field names) applied."""
    values = {**_values(name), **overrides}
    schema = OmegaConf.structured(GMappingConfig)
    try:
        node = OmegaConf.merge(schema, values)
    except Exception as err:  # unknown key or wrong type: name it
        raise ConfigError(f"slam config {name!r}: {err}".splitlines()[0]) from None
    return OmegaConf.to_object(node)
