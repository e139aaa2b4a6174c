"""What ``pip install slam-ann`` puts into site-packages: top-level import names ``slam_ann*`` only.

The repository keeps its top-level folders; pyproject.toml installs them under project names
(``training/`` -> ``slam_ann_training``, ``export/`` -> ``slam_ann_export``, ``configs/`` ->
``slam_ann_configs``). One test builds the wheel from a copy of the sources and checks its names
and that every source and data file landed in it; one checks the distribution installed in this
environment (editable or not) and its console scripts.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path, PurePosixPath

import pytest

REPO = Path(__file__).resolve().parents[2]
# repository folder -> the import name it installs as
FOLDERS = {
    "slam_ann": "slam_ann",
    "training": "slam_ann_training",
    "export": "slam_ann_export",
    "configs": "slam_ann_configs",
}
SHIPPED_SUFFIXES = {".py", ".yaml", ".json", ".pgm", ".md", ".c"}
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.egg-info", "build")


def _is_project_name(name: str) -> bool:
    return name == "slam_ann" or name.startswith("slam_ann_")


def _source_files() -> set[str]:
    """Every file the wheel must hold, as its path inside the wheel (folder renamed)."""
    expected = set()
    for folder, name in FOLDERS.items():
        root = REPO / folder
        for path in root.rglob("*"):
            if "__pycache__" in path.parts or not path.is_file():
                continue
            if path.suffix in SHIPPED_SUFFIXES or path.name.startswith(("LICENSE", "NOTICE")):
                expected.add(str(PurePosixPath(name, *path.relative_to(root).parts)))
    return expected


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    """The wheel built from a copy of the sources (no build/ or egg-info left in the checkout)."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    for folder in FOLDERS:
        shutil.copytree(REPO / folder, src / folder, ignore=IGNORE)
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
    done = subprocess.run([*cmd, "-w", str(out), str(src)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    (path,) = out.glob("slam_ann-*.whl")
    with zipfile.ZipFile(path) as zf:
        yield zf


def test_wheel_installs_only_slam_ann_top_level_names(wheel):
    names = wheel.namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == set(FOLDERS.values()), f"top-level names in the wheel: {sorted(top)}"
    assert all(_is_project_name(n) for n in top)
    (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
    assert set(wheel.read(top_level).decode().split()) == set(FOLDERS.values())


def test_wheel_holds_every_module_and_config(wheel):
    shipped = {n for n in wheel.namelist() if not n.split("/")[0].endswith(".dist-info")}
    missing = _source_files() - shipped
    # a new subpackage must be listed in pyproject.toml's [tool.setuptools] packages
    assert not missing, f"not in the wheel: {sorted(missing)[:20]}"
    assert "slam_ann_configs/hydra/launcher/slurm.yaml" in shipped
    assert "slam_ann_configs/train.yaml" in shipped


def test_wheel_console_scripts_point_into_the_wheel(wheel):
    (eps,) = [n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt")]
    shipped = set(wheel.namelist())
    scripts = [line.split("=", 1) for line in wheel.read(eps).decode().splitlines() if "=" in line]
    import tomllib
    from pathlib import Path

    declared = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())
    assert {k.strip() for k, _ in scripts} == set(declared["project"]["scripts"])
    for script, target in scripts:
        module = target.strip().split(":")[0]
        path = module.replace(".", "/")
        assert f"{path}.py" in shipped or f"{path}/__init__.py" in shipped, (script, module)


def test_installed_distribution_has_only_slam_ann_names():
    # site-packages only: a checkout's slam_ann.egg-info on sys.path is not what pip installed
    paths = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (dist,) = importlib.metadata.distributions(name="slam-ann", path=paths)
    top_level = set((dist.read_text("top_level.txt") or "").split())
    assert top_level == set(FOLDERS.values()), (
        f"installed top-level names {sorted(top_level)}: reinstall (pip install -e .)"
    )
    for ep in dist.entry_points.select(group="console_scripts"):
        assert _is_project_name(ep.module.split(".")[0]), ep
        assert importlib.util.find_spec(ep.module) is not None, ep
