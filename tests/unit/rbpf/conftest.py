"""Small simulated runs shared by the RBPF tests (generated in code, cached per session)."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import pytest

from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import DriveConfig, builtin_config
from slam_ann.sim.record import simulate_run
from slam_ann.sim.world import load_world


@lru_cache(maxsize=4)
def simulated(sensor: str = "gazebo", duration: float = 120.0, seed: int = 0, noise: bool = True):
    """A Turtlebot3-world run with the named sensor profile (noise-free if ``noise`` is False)."""
    sens = builtin_config(SensorConfig, "sensor", sensor)
    if not noise:
        sens = dataclasses.replace(
            sens,
            noise=dataclasses.replace(
                sens.noise,
                std0=0.0,
                std_slope=0.0,
                dropout_prob=0.0,
                outlier_prob=0.0,
                bias_enabled=False,
            ),
        )
    drive = builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    return simulate_run(load_world("turtlebot3_world"), None, sens, drive, duration, seed=seed)


@pytest.fixture(scope="session")
def tb3_run():
    """120 s of the default turtlebot3_world route with the gazebo sensor."""
    return simulated("gazebo", 120.0, 0, True)
