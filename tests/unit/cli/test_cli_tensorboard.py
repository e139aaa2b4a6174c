"""slam-ann-slam's TensorBoard logs, as TensorBoard's own reader reads them back."""

from __future__ import annotations

from io import BytesIO
from types import SimpleNamespace

import numpy as np
import pytest

from slam_ann.cli.slam import write_tensorboard


def fake_result(scans: int = 50, trials: int = 2):
    rng = np.random.default_rng(0)
    values = rng.normal(size=scans).astype(np.float32)
    records = [
        SimpleNamespace(
            neff=np.array([v]), best_weight=np.array([-v]), match_score=np.array([2 * v]),
            resampled=np.array([i % 2 == 0]), rounds=i % 7,
        )
        for i, v in enumerate(values)
    ]  # fmt: skip
    occ = np.full((30, 40), np.nan, np.float32)
    occ[:10] = 0.0
    occ[10:12] = 1.0
    maps = SimpleNamespace(occupancy=occ)
    return SimpleNamespace(records=records, trials=trials, trinary_map=lambda k: maps), values


def test_tensorboard_reads_back_scalars_and_images(tmp_path):
    ea_mod = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    result, values = fake_result()
    log_dir = write_tensorboard(result, tmp_path / "tb")
    (events,) = log_dir.iterdir()
    assert "tfevents" in events.name
    acc = ea_mod.EventAccumulator(str(events), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    neff = acc.Scalars("slam/neff")
    assert [e.step for e in neff] == list(range(50))
    assert np.array_equal(np.array([e.value for e in neff], dtype=np.float32), values)
    assert [e.value for e in acc.Scalars("slam/hill_climb_rounds")] == [i % 7 for i in range(50)]
    assert set(acc.Tags()["images"]) == {"map/trial_0", "map/trial_1"}
    (im,) = acc.Images("map/trial_0")
    from PIL import Image

    back = np.asarray(Image.open(BytesIO(im.encoded_image_string)))
    assert back.shape[:2] == (im.height, im.width) == (30, 40)
    # grey pixels in three equal channels; the map's top row (last occupancy row) comes first
    assert (back[..., 0] == back[..., 1]).all() and (back[..., 0] == back[..., 2]).all()
    assert back[0, 0, 0] != back[-1, 0, 0]
