"""RangeCorrector: mapminmax + tansig + linear output, metadata, and Lightning-free loading."""

import pickle
import subprocess
import sys

import pytest
import torch

from slam_ann.errors import ModelFileError, ShapeError
from slam_ann.sensor.corrector import (
    CHECKPOINT_KEY,
    CorrectorInfo,
    RangeCorrector,
    load_corrector,
    save_corrector,
)


def _net(hidden=4, features=("reading",), seed=0):
    torch.manual_seed(seed)
    m = RangeCorrector(hidden, features, dtype=torch.float64)
    x = torch.rand(100, len(features), dtype=torch.float64) * 3 + 0.2
    m.set_normalisation(x, x[:, 0] * 0.98 + 0.01)
    return m, x


def test_forward_is_mapminmax_tansig_purelin_by_hand():
    m, x = _net()
    xmin, xmax = x.min(0).values, x.max(0).values
    dmin, dmax = m.out_min[0], m.out_max[0]
    xn = 2 * (x - xmin) / (xmax - xmin) - 1  # MATLAB mapminmax with ymin=-1, ymax=1
    a = xn @ m.hidden.weight.T + m.hidden.bias
    z = 2 / (1 + torch.exp(-2 * a)) - 1  # tansig as the paper writes it
    yn = z @ m.output.weight[0] + m.output.bias[0]
    expect = (yn + 1) * (dmax - dmin) / 2 + dmin
    assert torch.allclose(m(x), expect, atol=1e-12)
    assert m(x).shape == (100,)
    assert m(x.reshape(10, 10, 1)).shape == (10, 10)


def test_normalisation_round_trip_and_constant_feature():
    m, x = _net(features=("reading", "beam_angle"))
    d = torch.linspace(0.1, 3.5, 7, dtype=torch.float64)
    assert torch.allclose(m.denormalise_target(m.normalise_target(d)), d, atol=1e-12)
    xc = x.clone()
    xc[:, 1] = 0.0  # a constant input (wall protocol: beam 0) gets gain 1, as MATLAB does
    m.set_normalisation(xc, xc[:, 0])
    assert torch.allclose(
        m.normalise_input(xc)[:, 1], torch.full((100,), -1.0, dtype=torch.float64)
    )
    assert torch.isfinite(m(xc)).all()


def test_shape_errors():
    m, _ = _net()
    with pytest.raises(ShapeError, match=r"\(\.\.\., 1\)"):
        m(torch.zeros(5, 2, dtype=torch.float64))
    with pytest.raises(ShapeError):
        RangeCorrector(0)
    with pytest.raises(ShapeError, match="unknown"):
        RangeCorrector(3, ("reading", "colour"))


def test_correct_passes_invalid_readings_through():
    m, _ = _net()
    m.info = CorrectorInfo(hidden=4, range_min=0.12, range_max=3.5)
    ranges = torch.tensor([[0.0, 0.05, 1.0, 3.6, 2.0]], dtype=torch.float32)
    out = m.to(torch.float32).correct(ranges)
    assert out[0, 0] == 0.0 and out[0, 1] == pytest.approx(0.05) and out[0, 3] == pytest.approx(3.6)
    with torch.no_grad():
        assert out[0, 2] == pytest.approx(float(m(torch.tensor([[1.0]]))), abs=1e-6)
    assert out.shape == ranges.shape and out.dtype == torch.float32


def test_save_load_round_trip_keeps_weights_and_info(tmp_path):
    m, x = _net(hidden=6, features=("reading", "beam_angle"))
    m.info = CorrectorInfo(
        hidden=6,
        features=("reading", "beam_angle"),
        profile="lds01",
        range_min=0.12,
        range_max=3.5,
        test_mse=9.6e-5,
        test_raw_mse=2.8e-4,
    )
    path = save_corrector(m, tmp_path / "c.pt")
    loaded = load_corrector(path)
    assert loaded.hidden_size == 6 and loaded.features == ("reading", "beam_angle")
    assert loaded.info.profile == "lds01" and loaded.info.test_mse == pytest.approx(9.6e-5)
    assert loaded.in_min.dtype == torch.float32 and not loaded.training
    assert torch.allclose(loaded(x.float()), m(x).float(), atol=1e-5)


def test_load_rejects_bad_files(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        load_corrector(tmp_path / "none.ckpt")
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ModelFileError, match="weights-only"):
        load_corrector(junk)

    class Evil:  # a pickled object: weights_only must refuse to run its code
        def __reduce__(self):
            return (print, ("pwned",))

    evil = tmp_path / "evil.ckpt"
    with open(evil, "wb") as f:
        pickle.dump({"x": Evil()}, f)
    with pytest.raises(ModelFileError, match="weights-only"):
        load_corrector(evil)

    m, _ = _net(hidden=4)
    payload = m.payload()
    payload["state_dict"]["hidden.weight"] = torch.zeros(5, 1)
    bad = tmp_path / "bad_shape.ckpt"
    torch.save({CHECKPOINT_KEY: payload}, bad)
    with pytest.raises(
        ModelFileError, match=r"'hidden.weight' has shape \(5, 1\), expected \(4, 1\)"
    ):
        load_corrector(bad)
    payload = m.payload()
    payload["state_dict"]["output.bias"] = torch.tensor([float("nan")])
    torch.save({CHECKPOINT_KEY: payload}, bad)
    with pytest.raises(ModelFileError, match="non-finite"):
        load_corrector(bad)
    payload = m.payload()
    payload["format"] = "something-else"
    torch.save({CHECKPOINT_KEY: payload}, bad)
    with pytest.raises(ModelFileError, match="not a range corrector"):
        load_corrector(bad)
    torch.save({"state_dict": {}}, bad)
    with pytest.raises(ModelFileError, match="hyper_parameters"):
        load_corrector(bad)


def test_load_from_lightning_style_hparams_without_payload(tmp_path):
    m, x = _net(hidden=3)
    state = {f"model.{k}": v.float() for k, v in m.state_dict().items()}
    path = tmp_path / "pl.ckpt"
    torch.save(
        {
            "state_dict": state,
            "hyper_parameters": {"hidden": 3, "features": ["reading"], "profile": "gazebo"},
        },
        path,
    )
    loaded = load_corrector(path)
    assert loaded.info.profile == "gazebo"
    assert torch.allclose(loaded(x.float()), m(x).float(), atol=1e-5)


def test_library_import_does_not_pull_lightning():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('lightning', 'pytorch_lightning', 'onnxruntime'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import slam_ann.sensor.corrector as c\n"
        "m = c.RangeCorrector(3)\n"
        "print('ok', 'lightning' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok False"
