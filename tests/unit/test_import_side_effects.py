"""Importing the CLI helpers and the training figure modules leaves the matplotlib backend and
OmegaConf's functions as they were; the figures draw without pyplot. (The one process-wide change
an import makes, ``OMP_WAIT_POLICY``, is tested in test_omp_wait_policy.py.)"""

import json
import subprocess
import sys

import pytest

MODULES = (
    "slam_ann.cli.common",
    "slam_ann_training.sweep",
    "slam_ann_training.sweep_summary",
    "slam_ann_training.figures",
)

PROBE = """
import json, sys
import matplotlib
matplotlib.use("svg")  # a user's choice, before our modules are imported
import omegaconf._utils as u, omegaconf.dictconfig as d
before = (matplotlib.get_backend(), d.is_structured_config_frozen is u.is_structured_config_frozen)
for name in sys.argv[1:]:
    __import__(name)
after = (matplotlib.get_backend(), d.is_structured_config_frozen is u.is_structured_config_frozen)
print(json.dumps([before, after, "matplotlib.pyplot" in sys.modules]))
"""


@pytest.mark.parametrize("module", MODULES)
def test_import_leaves_matplotlib_and_omegaconf_alone(module):
    r = subprocess.run(
        [sys.executable, "-c", PROBE, module], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr[-2000:]
    before, after, pyplot = json.loads(r.stdout)
    assert after == before == ["svg", True]
    assert not pyplot


def test_sweep_plot_draws_without_pyplot(tmp_path):
    code = f"""
import matplotlib, sys
matplotlib.use("svg")
from slam_ann_training.sweep import _plot
rows = [dict(status="finished", optim="lm", hidden=h, test_corrected_mse=1e-4 / h,
             heldout_corrected_mse=None, test_raw_mse=1e-3) for h in (1, 2)]
_plot(rows, rows[1], __import__("pathlib").Path({str(tmp_path / "p.png")!r}))
assert matplotlib.get_backend() == "svg" and "matplotlib.pyplot" not in sys.modules
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
