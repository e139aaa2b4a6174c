"""Idle OpenMP threads sleep: every package sets OMP_WAIT_POLICY before torch can load libgomp.

libgomp reads the variable once, when it loads (torch loads it; the C kernels bind to that copy),
so setting it later has no effect: the variable must be in the environment before ``torch`` is
imported by any of the installed packages.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = (
    "import os, sys\n"
    "import {module}\n"
    "print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)\n"
)


def _run(module: str, env_value: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if env_value is not None:
        env["OMP_WAIT_POLICY"] = env_value
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(module=module)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


@pytest.mark.parametrize("module", ["slam_ann", "slam_ann_training", "slam_ann_export"])
def test_packages_set_passive_before_torch(module):
    # The package itself must not have imported torch yet (else the setting came too late).
    assert _run(module, None) == "PASSIVE False"


def test_a_users_value_wins():
    assert _run("slam_ann", "ACTIVE") == "ACTIVE False"
