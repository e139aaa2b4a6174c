"""Shared fixtures. Tests generate tiny data in code or read credited slices from tests/data/."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

DATA_DIR = Path(__file__).parent / "data"

# Keep the suite's thread count predictable on the 2-core CI machines.
torch.set_num_threads(int(os.environ.get("SLAM_ANN_TEST_THREADS", "2")))


def pytest_collection_modifyitems(config, items):
    """Skip ``gpu`` tests when CUDA is absent (they are never the only coverage of a path)."""
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def data_dir() -> Path:
    """The folder of committed test data (each file credited in its README)."""
    return DATA_DIR


@pytest.fixture
def generator() -> torch.Generator:
    """A torch generator with a fixed seed."""
    return torch.Generator().manual_seed(1234)
