"""Mutable mirrors of the frozen schemas: what Hydra composes into, turned back into the schema."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import pytest
from omegaconf import OmegaConf

from slam_ann.errors import ConfigError
from slam_ann.typed_config import frozen_object, mutable_schema


@dataclass(frozen=True)
class Inner:
    width: float = 2.0
    sizes: tuple[float, ...] = (0.3, 0.15)

    def __post_init__(self) -> None:
        if not self.width > 0:
            raise ConfigError(f"inner.width must be > 0, got {self.width}")


@dataclass(frozen=True)
class Outer:
    name: str = "a"
    inner: Inner = field(default_factory=Inner)
    maybe: Inner | None = None
    items: list[Inner] = field(default_factory=list)


def test_the_mirror_is_mutable_and_merges_into_a_null_node():
    mirror = mutable_schema(Outer)
    assert mirror.__name__ == "Outer"
    instance = mirror()
    instance.name = "b"  # mutable; the schema itself is not
    with pytest.raises(dataclasses.FrozenInstanceError):
        Outer().name = "b"
    assert mutable_schema(Outer) is mirror and mutable_schema(mirror) is mirror
    node = OmegaConf.structured(mirror)
    assert not OmegaConf.is_readonly(node)
    # a group option merged into a field that starts out null (what Hydra does)
    merged = OmegaConf.merge(node, {"maybe": {"width": 3.0}, "items": [{"width": 1.0}]})
    obj = frozen_object(OmegaConf.to_object(merged))
    assert type(obj) is Outer and type(obj.maybe) is Inner and type(obj.items[0]) is Inner
    assert (obj.maybe.width, obj.items[0].width, obj.inner.width) == (3.0, 1.0, 2.0)


def test_the_frozen_schema_validates_the_composed_values():
    node = OmegaConf.merge(OmegaConf.structured(mutable_schema(Outer)), {"inner": {"width": -1}})
    with pytest.raises(ConfigError, match="inner.width must be > 0, got -1"):
        frozen_object(OmegaConf.to_object(node))


def test_a_composed_config_pickles_with_its_mirror_by_reference():
    # Launchers (joblib, submitit, Ray) pickle the composed config for their worker processes.
    import pickle
    import subprocess
    import sys

    from slam_ann.rbpf.config import GMappingConfig

    node = OmegaConf.merge(OmegaConf.structured(mutable_schema(GMappingConfig)), {"particles": 7})
    blob = pickle.dumps(node)
    back = pickle.loads(blob)
    assert frozen_object(OmegaConf.to_object(back)) == GMappingConfig(particles=7)
    # A fresh process that never built the mirror gets it on unpickling.
    code = (
        "import pickle, sys; from omegaconf import OmegaConf; "
        "from slam_ann.typed_config import frozen_object; "
        "cfg = frozen_object(OmegaConf.to_object(pickle.loads(sys.stdin.buffer.read()))); "
        "print(type(cfg).__module__, type(cfg).__name__, cfg.particles)"
    )
    r = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    assert r.stdout.decode().split() == ["slam_ann.rbpf.config", "GMappingConfig", "7"]
