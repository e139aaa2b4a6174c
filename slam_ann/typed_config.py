"""Plain data -> frozen config dataclasses, without Hydra, and the checks they share.

Hydra builds the apps' configs from their structured schemas; code that reads a config from a
YAML file or a stored ``report.json`` goes through ``config_from_dict`` instead, which applies the
same rules: every key must be a field, nested dataclasses recurse, and the schema's
``__post_init__`` validates the values (a bad value raises ``ConfigError``, never repaired).
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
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


def set_tuple(obj: Any, name: str, length: int, prefix: str) -> None:
    """Store field ``name`` of the frozen ``obj`` as a tuple of ``length`` floats, or raise
    ``ConfigError`` ``"<prefix>.<name> must have <length> values"``. For ``__post_init__``."""
    value = tuple(float(v) for v in getattr(obj, name))
    if len(value) != length:
        raise ConfigError(f"{prefix}.{name} must have {length} values, got {list(value)}")
    object.__setattr__(obj, name, value)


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


# ---------------------------------------------------------------------------------------------
# Mutable mirrors of frozen schemas, for Hydra's composition
#
# OmegaConf makes every node built from a frozen dataclass read-only, so Hydra could not merge a
# group option into a node that starts out null (``world=corridor_loop`` and its nested corridor
# parameters). The apps therefore register a mutable mirror of each schema (same name, fields,
# types and defaults; nested dataclasses mirrored too) and turn the composed mirror back into
# the frozen dataclass, whose ``__post_init__`` then validates, as Hydra would have.

_MIRRORS: dict[type, type] = {}
_FROZEN: dict[type, type] = {}
# A mirror lives in this module under a name that encodes its schema's module and name, so a
# launcher that pickles a composed config (joblib, submitit, Ray) pickles the mirror class by
# reference, and a worker process that has not built it yet gets it through __getattr__ below.
_MIRROR_PREFIX = "Mirror__"


def _module_name(schema: type) -> str:
    # An app run as ``python -m slam_ann.cli.slam`` defines its schema in ``__main__``: name the
    # module it was run as, which a worker process can import.
    module = schema.__module__
    if module == "__main__":
        spec = getattr(sys.modules["__main__"], "__spec__", None)
        module = spec.name if spec is not None and spec.name else module
    return module


def _mirror_name(schema: type) -> str:
    parts = [*_module_name(schema).split("."), schema.__qualname__]
    if any("__" in p or "." in p for p in parts):
        raise ValueError(f"cannot mirror {schema.__module__}.{schema.__qualname__}")
    return _MIRROR_PREFIX + "__".join(parts)


def __getattr__(name: str) -> Any:
    # PEP 562: ``Mirror__<module parts>__<class>`` builds the mirror on first use in this process.
    if not name.startswith(_MIRROR_PREFIX):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    *module, qualname = name[len(_MIRROR_PREFIX) :].split("__")
    schema = getattr(importlib.import_module(".".join(module)), qualname)
    return mutable_schema(schema)


def _mirror_hint(hint: Any) -> Any:
    # The type hint with every dataclass in it replaced by its mirror (unchanged when none is).
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return mutable_schema(hint)
    args = typing.get_args(hint)
    if not args:
        return hint
    new = tuple(_mirror_hint(a) for a in args)
    if all(a is b for a, b in zip(new, args, strict=True)):
        return hint
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return typing.Union[new]  # noqa: UP007 - built from a tuple of types
    return origin[new]


def _rebuild(value: Any, target) -> Any:
    # ``value`` with every dataclass instance whose class ``target`` maps to another class rebuilt
    # as that class, innermost first; lists, tuples and dicts recurse, anything else is kept.
    is_instance = dataclasses.is_dataclass(value) and not isinstance(value, type)
    cls = target(type(value)) if is_instance else None
    if cls is not None:
        fields = dataclasses.fields(value)
        return cls(**{f.name: _rebuild(getattr(value, f.name), target) for f in fields})
    if isinstance(value, list | tuple):
        return type(value)(_rebuild(v, target) for v in value)
    if isinstance(value, dict):
        return {k: _rebuild(v, target) for k, v in value.items()}
    return value


def _to_mirror(value: Any) -> Any:
    return _rebuild(value, mutable_schema)


def mutable_schema(schema: type) -> type:
    """A mutable dataclass mirroring the dataclass ``schema`` (cached): the same name, fields,
    types and defaults, with nested dataclasses mirrored; ``frozen_object`` turns an instance
    back into ``schema``."""
    if schema in _FROZEN:
        return schema
    if schema in _MIRRORS:
        return _MIRRORS[schema]
    hints = typing.get_type_hints(schema)
    specs = []
    for f in dataclasses.fields(schema):
        kwargs: dict[str, Any] = {}
        if f.default_factory is not dataclasses.MISSING:
            kwargs["default_factory"] = lambda make=f.default_factory: _to_mirror(make())
        elif dataclasses.is_dataclass(f.default):
            kwargs["default_factory"] = lambda value=f.default: _to_mirror(value)
        elif f.default is not dataclasses.MISSING:
            kwargs["default"] = f.default
        specs.append((f.name, _mirror_hint(hints[f.name]), dataclasses.field(**kwargs)))
    # The schema's own name (OmegaConf's messages print it), this module's qualified name.
    mirror = dataclasses.make_dataclass(schema.__name__, specs)
    mirror.__module__, mirror.__qualname__ = __name__, _mirror_name(schema)
    mirror.__doc__ = schema.__doc__
    globals()[mirror.__qualname__] = mirror
    _MIRRORS[schema], _FROZEN[mirror] = mirror, schema
    return mirror


def frozen_object(value: Any) -> Any:
    """``value`` with every mirror instance (``mutable_schema``) rebuilt, innermost first, as
    its frozen dataclass (whose ``__post_init__`` validates); lists, tuples and dicts recurse."""
    return _rebuild(value, _FROZEN.get)
