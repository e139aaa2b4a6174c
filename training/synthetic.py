"""Small synthetic calibration tables for tests and benchmarks (the wall protocol, in memory).

The calibration protocol: beam 0 faces a flat wall at known distances, ``n`` readings per stand.
This samples it straight from ``RangeErrorModel``; the full simulator with its CLI is
``slam-ann-calibrate``. The table's ``meta["sensor"]`` records the sensor config, so training
reports the irreducible noise floor.
"""

from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import torch
from omegaconf import OmegaConf

from slam_ann.io.calibration import CalibrationTable
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import SensorConfig
from slam_ann_training.data import sensor_from_meta

SENSOR_CONFIGS = resources.files("slam_ann_configs").joinpath("sensor")


def load_sensor_profile(name: str) -> SensorConfig:
    """``configs/sensor/<name>.yaml`` as a ``SensorConfig`` (e.g. ``lds01``, ``gazebo``)."""
    text = SENSOR_CONFIGS.joinpath(f"{name}.yaml").read_text()
    raw = OmegaConf.to_container(OmegaConf.create(text), resolve=True)
    sensor = sensor_from_meta({"sensor": raw})
    if sensor is None:
        raise ValueError(f"configs/sensor/{name}.yaml is not a valid SensorConfig")
    return sensor


def grid(start: float, stop: float, step: float) -> np.ndarray:
    """Distances ``start, start + step, ..., stop`` (inclusive), rounded to 1e-6 m."""
    n = int(round((stop - start) / step)) + 1
    return np.round(start + step * np.arange(n), 6)


def wall_table(
    sensor: SensorConfig,
    distances: np.ndarray,
    per_distance: int,
    generator: torch.Generator,
) -> CalibrationTable:
    """``len(distances) * per_distance`` readings of a wall at each distance (m), beam angle 0."""
    d = np.repeat(np.asarray(distances, dtype=np.float64), per_distance)
    r = RangeErrorModel(sensor).sample(torch.from_numpy(d)[None], generator)[0]
    return CalibrationTable(
        true_distance=d,
        reading=r.to(torch.float64).numpy(),
        beam_angle=np.zeros_like(d),
        profile=sensor.name,
        unit=sensor.unit,
        meta={
            "sensor": dataclasses.asdict(sensor),
            "protocol": "wall, beam 0",
            "per_distance": per_distance,
        },
    )
