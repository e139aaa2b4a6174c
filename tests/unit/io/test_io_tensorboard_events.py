"""slam_ann.io.tensorboard_events: what TensorBoard's own reader makes of the files it writes."""

import numpy as np
import pytest

from slam_ann.io.tensorboard_events import EventWriter, crc32c, masked_crc32c


def test_crc32c_check_values():
    # The CRC-32C check value (RFC 3720 B.4 test pattern "123456789") and two edge inputs.
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0
    assert crc32c(bytes(32)) == 0x8A9136AA  # 32 zero bytes, RFC 3720 B.4
    assert masked_crc32c(b"") == 0xA282EAD8


def test_tensorboard_reads_back_scalars_and_images(tmp_path):
    ea_mod = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    w = EventWriter(tmp_path / "tb")
    values = np.random.default_rng(0).normal(size=50).astype(np.float32)
    for i, v in enumerate(values):
        w.add_scalar("slam/neff", float(v), i)
        w.add_scalar("slam/rounds", i % 7, i)
    img = (np.arange(30 * 40) % 251).astype(np.uint8).reshape(30, 40)
    w.add_gray_image("map/trial_0", img, 0)
    path = w.close()
    assert path.parent == tmp_path / "tb" and "tfevents" in path.name
    assert [p.name for p in (tmp_path / "tb").iterdir()] == [path.name]  # no temporary left

    acc = ea_mod.EventAccumulator(str(path), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    neff = acc.Scalars("slam/neff")
    assert [e.step for e in neff] == list(range(50))
    assert np.array_equal(np.array([e.value for e in neff], dtype=np.float32), values)
    assert [e.value for e in acc.Scalars("slam/rounds")] == [float(i % 7) for i in range(50)]
    (im,) = acc.Images("map/trial_0")
    assert (im.height, im.width) == (30, 40)
    from io import BytesIO

    from PIL import Image

    back = np.asarray(Image.open(BytesIO(im.encoded_image_string)))
    assert np.array_equal(back, img)


def test_a_colour_image_is_refused(tmp_path):
    with pytest.raises(ValueError, match="grayscale"):
        EventWriter(tmp_path).add_gray_image("x", np.zeros((4, 4, 3), np.uint8), 0)
