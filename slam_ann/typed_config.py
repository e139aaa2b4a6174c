"""Plain data -> frozen config dataclasses, without Hydra, and the checks they share.

Hydra builds the apps' configs from their structured schemas; code that reads a config from a
YAML file or a stored ``report.json`` goes through ``config_from_dict`` instead, which applies the
same rules: every key must be a field, nested dataclasses recurse, and the schema's
``__post_init__`` validates the values (a bad value raises ``ConfigError``, never repaired).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

from slam_ann.errors import ConfigError


def _dataclass_of(hint: Any) -> type | None:
    # The dataclass a field holds: ``X`` or ``X | None``.
    if dataclasses.is_dataclass(hint):
        return hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        kinds = [a for a in typing.get_args(hint) if dataclasses.is_dataclass(a)]
        return kinds[0] if len(kinds) == 1 else None
    return None


def config_from_dict(schema: type, data: Any, where: str = "<config>") -> Any:
    """Build the frozen dataclass ``schema`` from plain YAML/JSON data ``data`` (a dict).

    Nested dataclass fields recurse (``where`` grows by ``": <field>"``), lists become tuples
    where the field is a tuple (inner lists too). Raises ``ConfigError`` naming ``where``: for
    data that is not a mapping, an unknown key (with the schema's keys), or a field the schema
    cannot take; the schema's ``__post_init__`` validates the values themselves."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where}: expected a mapping of {schema.__name__}'s keys, got "
            f"{type(data).__name__} ({data!r})"
        )
    hints = typing.get_type_hints(schema)
    names = [f.name for f in dataclasses.fields(schema)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {unknown} for {schema.__name__} (expected one of {names})"
        )
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        nested = _dataclass_of(hint)
        if nested is not None and isinstance(value, dict):
            value = config_from_dict(nested, value, f"{where}: {name}")
        elif isinstance(value, list) and typing.get_origin(hint) is tuple:
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[name] = value
    try:
        return schema(**kwargs)
    except TypeError as err:  # e.g. a required field left out
        raise ConfigError(f"{where}: {schema.__name__}: {err}") from None


def require_positive(prefix: str, obj: Any, *names: str) -> None:
    """Raise ``ConfigError`` ``"<prefix>.<name> must be > 0, got <value>"`` for the first field
    of ``names`` on ``obj`` that is not > 0 (NaN included). For ``__post_init__`` checks."""
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{prefix}.{name} must be > 0, got {value}")


def require_choice(key: str, value: Any, choices: tuple) -> None:
    """Raise ``ConfigError`` ``"<key> must be one of [...], got <value>"`` unless ``value`` is
    one of ``choices``. For ``__post_init__`` checks."""
    if value not in choices:
        raise ConfigError(f"{key} must be one of {list(choices)}, got {value!r}")
