"""slam-ann-simulate and slam-ann-calibrate end to end, in temporary folders, tiny durations."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module

from slam_ann.errors import LogFormatError, WorldError
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.calibration import read_calibration_table
from slam_ann.io.map_server import read_map, write_map
from slam_ann.io.rosbag import read_bag
from slam_ann.io.tum import read_tum
from slam_ann.sim.world import World, box


def _compose(app: str, overrides: list[str]):
    from slam_ann.cli.runs import normalise_overrides

    with initialize_config_module(config_module="slam_ann_configs", version_base=None):
        return compose(app, overrides=normalise_overrides(overrides))


def _simulate(overrides: list[str]):
    from slam_ann.cli.simulate import simulate

    return simulate(_compose("simulate", [*overrides, "progress=false"]))


def _room_map(tmp_path: Path) -> Path:
    world = World(
        "room",
        (
            box(-0.2, -0.2, 3.2, 0.0),
            box(-0.2, 2.0, 3.2, 2.2),
            box(-0.2, 0.0, 0.0, 2.0),
            box(3.0, 0.0, 3.2, 2.0),
        ),
        spawn_points=np.array([[1.0, 1.0]]),
    )
    return write_map(world.rasterise(0.05), tmp_path / "room.yaml")


def _route(tmp_path: Path, waypoints: str, name: str = "route.yaml") -> Path:
    p = tmp_path / name
    p.write_text(f"start_pose: [0.6, 0.6, 0.0]\nwaypoints: {waypoints}\n")
    return p


def test_simulate_builtin_world_writes_the_contract(tmp_path, capsys):
    out = tmp_path / "run"
    paths = _simulate(
        ["world=turtlebot3_world", "sensor=lds01", "duration_s=1.5", "seed=3", f"out={out}"]
    )
    printed = capsys.readouterr().out
    assert f"wrote {out / 'bag'}" in printed and "gt_trajectory.tum" in printed
    log = read_bag(out / "bag")
    assert log.num_scans == 7 and log.laser.profile == "lds01"
    assert log.laser.time_increment == pytest.approx(0.2 / 360, rel=1e-6)
    np.testing.assert_allclose(log.odom[0], [-2.0, -0.5, 0.0], atol=1e-12)  # true start, world
    gt = read_map(out / "gt_map.yaml")
    assert gt.grid == GridSpec(-3.8, -3.9, 0.05, 180, 156)
    tum = read_tum(out / "gt_trajectory.tum")
    assert len(tum) == 7 and tum.stamps[0] == pytest.approx(1.7e9)
    assert paths["bag"] == out / "bag"


def test_simulate_map_world_with_route_and_ros1(tmp_path):
    maps = tmp_path / "my maps"  # a space in the path survives the override rewrite
    maps.mkdir()
    yaml_path = _room_map(maps)
    route = _route(tmp_path, "[[2.4, 0.6], [2.4, 1.4]]")
    out = tmp_path / "run"
    _simulate(
        [f"world={yaml_path}", f"route={route}", "sensor=gazebo", "bag_format=ros1", f"out={out}"]
    )
    assert sorted(p.name for p in out.iterdir()) == [
        "gt_map.pgm",
        "gt_map.yaml",
        "gt_trajectory.tum",
        "run.bag",
    ]
    log = read_bag(out / "run.bag")
    # The run ends with the route: 2.6 m at 0.12 m/s (22 s), a quarter turn (3 s), slowing down.
    assert 24.0 < log.duration < 30.0
    np.testing.assert_allclose(log.gt_poses[-1, :2], [2.4, 1.4], atol=0.05)
    valid = log.valid_mask()
    assert valid.mean() > 0.99  # a closed 3 x 2 m room: every beam sees a wall
    # The ground truth keeps the map's own frame and cells.
    gt = read_map(out / "gt_map.yaml")
    src = read_map(yaml_path)
    assert gt.grid == src.grid
    assert np.array_equal(np.nan_to_num(gt.occupancy, nan=-1), np.nan_to_num(src.occupancy, nan=-1))


def test_bad_inputs_fail_naming_the_file(tmp_path):
    out = tmp_path / "run"
    yaml_path = _room_map(tmp_path)
    through = _route(tmp_path, "[[2.4, 0.6], [5.0, 0.6]]", "far.yaml")
    with pytest.raises(WorldError, match=r"far.yaml: waypoint 1 \(5.000, 0.600\) lies outside"):
        _simulate([f"world={yaml_path}", f"route={through}", f"out={out}"])
    wall = _route(tmp_path, "[[2.4, 0.6], [2.4, 2.6]]", "wall.yaml")
    with pytest.raises(WorldError, match=r"wall.yaml: .*waypoint 1 \(2.400, 2.600\)"):
        _simulate([f"world={yaml_path}", f"route={wall}", f"out={out}"])
    missing = tmp_path / "missing.yaml"
    missing.write_text(yaml_path.read_text().replace("room.pgm", "gone.pgm"))
    with pytest.raises(LogFormatError, match="gone.pgm"):
        _simulate([f"world={missing}", f"route={through}", f"out={out}"])
    empty = write_map(
        OccupancyMap(np.zeros((20, 20), np.float32), GridSpec(0, 0, 0.1, 20, 20)),
        tmp_path / "empty.yaml",
    )
    with pytest.raises(WorldError, match="empty.yaml: world 'empty' has no walls"):
        _simulate([f"world={empty}", f"route={through}", f"out={out}"])
    with pytest.raises(WorldError, match="has no default route"):
        _simulate([f"world={yaml_path}", f"out={out}"])
    assert not out.exists()  # nothing half-written


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _script(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def test_console_scripts(tmp_path):
    """The installed entry points: a success, and a one-line error that leaves no folder."""
    out = tmp_path / "sim"
    ok = _run(
        [
            _script("slam-ann-simulate"),
            "world=corridor_loop",
            "sensor=gazebo",
            "duration_s=1",
            "seed=1",
            f"out={out}",
        ]
    )
    assert ok.returncode == 0, ok.stderr
    assert (out / "bag" / "metadata.yaml").is_file() and (out / "gt_map.pgm").is_file()
    bad = tmp_path / "bad"
    route = _route(tmp_path, "[[0.6, 0.6], [0.6, -3.0]]", "r.yaml")
    err = _run(
        [_script("slam-ann-simulate"), "world=corridor_loop", f"route={route}", f"out={bad}"]
    )
    assert err.returncode == 1
    lines = [ln for ln in err.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "r.yaml" in lines[0]
    assert not bad.exists()
    cal = tmp_path / "cal"
    res = _run(
        [
            _script("slam-ann-calibrate"),
            "sensor=lds01",
            "seed=2",
            f"out={cal}",
            "calibration.readings_per_distance=50",
        ]
    )
    assert res.returncode == 0, res.stderr
    table = read_calibration_table(cal / "calibration.csv")
    assert len(table) == 35 * 50 and table.profile == "lds01"
    meta = json.loads((cal / "calibration.json").read_text())
    assert meta["seed"] == 2 and meta["sensor"]["name"] == "lds01"
    held = read_calibration_table(cal / "heldout.csv")
    np.testing.assert_allclose(held.distances[[0, -1]], [0.15, 3.45])


def test_calibrate_protocol_follows_the_sensor(tmp_path):
    from slam_ann.cli.calibrate import calibrate

    gz = _compose("calibrate", ["sensor=gazebo", f"out={tmp_path / 'g'}"])
    assert gz.calibration.readings_per_distance == 2500
    assert list(gz.calibration.extra_distances) == [0.05]
    lds = _compose(
        "calibrate",
        [
            "sensor=lds01",
            f"out={tmp_path / 'l'}",
            "calibration.distances=heldout",
            "calibration.readings_per_distance=10",
        ],
    )
    assert lds.calibration.start == 0.1
    written = calibrate(lds)
    assert list(written) == ["calibration"]  # heldout asked for: no second table
    t = read_calibration_table(written["calibration"])
    np.testing.assert_allclose(t.distances[[0, -1]], [0.15, 3.45])


@pytest.mark.parametrize("world", ["turtlebot3_world", "turtlebot3_house", "corridor_loop"])
@pytest.mark.parametrize("sensor", ["gazebo", "lds01"])
def test_every_world_and_sensor_option_composes(world, sensor):
    from slam_ann.cli.common import to_object
    from slam_ann.sim.config import DriveConfig, WorldConfig, builtin_config
    from slam_ann.sim.world import builtin_world_config

    cfg = to_object(_compose("simulate", [f"world={world}", f"sensor={sensor}", "out=x"]))
    assert cfg.world == builtin_world_config(world) and cfg.world.name == world
    assert cfg.sensor.name == sensor
    assert cfg.drive == builtin_config(DriveConfig, "drive", "turtlebot3_burger")
    assert isinstance(cfg.world, WorldConfig) and cfg.duration_s is None


def test_config_typos_fail_at_compose_time(tmp_path):
    from hydra.errors import ConfigCompositionException

    from slam_ann.errors import ConfigError
    from slam_ann.sim.config import DriveConfig
    from slam_ann.typed_config import config_from_dict

    with pytest.raises(ConfigCompositionException):
        _compose("simulate", ["drive.cruise_sped=0.1", "out=x"])
    with pytest.raises(ConfigError, match=r"d.yaml: unknown key\(s\) \['cruise_sped'\]"):
        config_from_dict(DriveConfig, {"cruise_sped": 0.1}, "d.yaml")


def test_simulate_and_calibrate_take_device_auto(tmp_path):
    # docs/usage.md: every app takes device=auto|cpu|cuda; auto is CUDA when torch has one.
    from slam_ann.cli.common import to_object

    paths = _simulate(
        ["world=turtlebot3_world", "duration_s=0.5", "device=auto", f"out={tmp_path / 'sim'}"]
    )
    assert read_bag(paths["bag"]).num_scans >= 1
    cal = tmp_path / "cal"
    res = _run(
        [
            _script("slam-ann-calibrate"),
            "sensor=lds01",
            "device=auto",
            f"out={cal}",
            "calibration.readings_per_distance=5",
            "calibration.write_heldout=false",
        ]
    )
    assert res.returncode == 0, res.stderr
    assert len(read_calibration_table(cal / "calibration.csv")) == 35 * 5
    with pytest.raises(Exception, match="device: must be auto, cpu or cuda"):
        to_object(_compose("calibrate", ["device=gpu", "out=x"]))
