"""export: ONNX graph, metadata, parity within 1e-5 m, and refusal that writes nothing."""

import hashlib
import json
import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

import slam_ann
from slam_ann.errors import ConfigError, ModelFileError
from slam_ann.runtime import METADATA_KEYS, REQUIRED_KEYS, OnnxRangeCorrector
from slam_ann.runtime.metadata import decode_metadata, encode_metadata
from slam_ann.sensor.corrector import CorrectorInfo, save_corrector
from slam_ann.sensor.corrector import RangeCorrector as TorchCorrector
from slam_ann_export import onnx_export
from slam_ann_export.config import ExportConfig
from slam_ann_export.metadata import config_hash, corrector_metadata, created_now
from slam_ann_export.onnx_export import corrector_graph, export_corrector
from slam_ann_export.parity import parity_inputs

BAND = (0.12, 3.5)
TOL = 1e-5  # m: the parity bound
N_PARITY = 100_000  # readings: the parity sample


def make_corrector(hidden=20, features=("reading",), seed=0):
    """Shaped like an LM-trained net (|W1| ~ 15 on [-1, 1] inputs), float32, LDS-01 band."""
    g = torch.Generator().manual_seed(seed)
    info = CorrectorInfo(
        hidden=hidden,
        features=tuple(features),
        profile="lds01",
        unit=2,
        range_min=BAND[0],
        range_max=BAND[1],
        train_mse=9e-5,
        test_mse=1e-4,
        test_raw_mse=3e-4,
    )
    m = TorchCorrector(hidden, features, info=info)
    lo = {"reading": 0.19, "beam_angle": 0.0, "intensity": 0.0}
    hi = {"reading": 3.45, "beam_angle": 2 * np.pi, "intensity": 4000.0}
    with torch.no_grad():
        m.hidden.weight.copy_(torch.randn(hidden, len(features), generator=g) * 15)
        m.hidden.bias.copy_(torch.randn(hidden, generator=g) * 15)
        m.output.weight.copy_(torch.randn(1, hidden, generator=g) * 0.5)
        m.output.bias.copy_(torch.randn(1, generator=g) * 0.1)
        x = torch.tensor([[lo[f] for f in features], [hi[f] for f in features]])
        m.set_normalisation(x, torch.tensor([0.2, 3.4]))
    return m.eval()


def independent_parity(model, path, x):
    """max |ORT - torch| with a plain onnxruntime session (not the code under test)."""
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"ranges": x})[0][:, 0].astype(np.float64)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).double().numpy()
    return float(np.abs(got - ref).max())


def test_export_writes_a_checked_graph_with_metadata_and_parity(tmp_path):
    model = make_corrector()
    res = export_corrector(model, tmp_path / "out" / "model.onnx")
    assert res.path.is_file() and res.sidecar == tmp_path / "out" / "model.json"
    proto = onnx.load(res.path)
    onnx.checker.check_model(proto, full_check=True)
    assert max(o.version for o in proto.opset_import if o.domain == "") >= 17
    (inp,), (out,) = proto.graph.input, proto.graph.output
    assert inp.name == "ranges" and out.name == "corrected"
    assert (
        inp.type.tensor_type.elem_type == out.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    )
    dims = [(d.dim_param, d.dim_value) for d in inp.type.tensor_type.shape.dim]
    assert dims == [("batch", 0), ("", 1)]  # dynamic batch, F = 1
    assert [(d.dim_param, d.dim_value) for d in out.type.tensor_type.shape.dim] == dims
    assert [n.op_type for n in proto.graph.node] == ["Gemm", "Gemm", "Gemm", "Tanh", "Gemm"]

    props = {p.key: p.value for p in proto.metadata_props}
    assert set(REQUIRED_KEYS) <= set(props) <= set(METADATA_KEYS)
    assert props["features"] == "reading" and props["hidden"] == "20"
    assert props["profile"] == "lds01" and props["unit"] == "2"
    assert (props["range_min"], props["range_max"]) == ("0.12", "3.5")
    assert (props["train_mse"], props["test_mse"], props["val_mse"]) == ("9e-05", "0.0001", "null")
    assert props["package_version"] == slam_ann.__version__
    assert props["config_hash"] == "none" and props["parity_readings"] == str(N_PARITY)
    assert props["created"].endswith("Z") and len(props["created"]) == len("2024-01-01T00:00:00Z")

    assert res.parity.n == N_PARITY and res.parity.passed
    assert 0 < res.parity.max_abs_diff <= TOL
    assert float(props["parity_max_abs_diff"]) == res.parity.max_abs_diff
    x = parity_inputs(model, N_PARITY)
    assert x[:, 0].min() == 0.0 and x[:, 0].max() >= 1.25 * BAND[1]  # spans and exceeds
    assert independent_parity(model, res.path, x) <= TOL

    side = json.loads(res.sidecar.read_text())
    assert side["sha256"] == hashlib.sha256(res.path.read_bytes()).hexdigest()
    assert side["parity"]["max_abs_diff"] == res.parity.max_abs_diff
    assert side["metadata"] == props


@pytest.mark.parametrize("fold, nodes", [("output", 5), ("all", 3), ("none", 10)])
@pytest.mark.parametrize(
    "hidden, features", [(60, ("reading",)), (20, ("reading", "beam_angle", "intensity"))]
)
def test_every_fold_and_width_keeps_parity(tmp_path, fold, nodes, hidden, features):
    model = make_corrector(hidden, features, seed=hidden)
    res = export_corrector(model, tmp_path / "m.onnx", fold=fold, parity_readings=20_000)
    assert len(res.nodes) == nodes and res.parity.max_abs_diff <= TOL
    x = parity_inputs(model, 20_000, seed=1)
    assert independent_parity(model, res.path, x) <= TOL
    rc = OnnxRangeCorrector.from_onnx(res.path)
    assert rc.features == tuple(features) and rc.hidden == hidden


def test_folding_the_input_side_rounds_differently_from_torch(tmp_path):
    """Why the default keeps the input scaling unfolded: folded, the error nears 1e-5 m (a torch
    float32 net is itself ~5e-6 m from its float64 value here; the default tracks its rounding)."""
    diffs = {"output": [], "all": []}
    for seed in range(6):
        model = make_corrector(seed=seed)
        for fold in diffs:
            res = export_corrector(
                model,
                tmp_path / f"{fold}.onnx",
                fold=fold,
                tolerance=1.0,
                parity_readings=50_000,
                sidecar=False,
            )
            diffs[fold].append(res.parity.max_abs_diff)
    assert max(diffs["output"]) <= TOL / 2
    assert max(diffs["all"]) > 1.5 * max(diffs["output"])


def test_parity_failure_writes_nothing_and_says_why(tmp_path, monkeypatch):
    model = make_corrector()
    out = tmp_path / "model.onnx"
    out.write_bytes(b"previous export")
    real_graph = onnx_export.corrector_graph

    def perturbed_graph(m, *args, **kwargs):
        bad = make_corrector()
        with torch.no_grad():
            bad.output.bias += 1e-4  # x (3.4 - 0.2) / 2 m per normalised unit = 1.6e-4 m
        return real_graph(bad, *args, **kwargs)

    monkeypatch.setattr(onnx_export, "corrector_graph", perturbed_graph)
    with pytest.raises(
        ModelFileError,
        match=r"parity check failed: max \|onnxruntime - torch\| = "
        r"1\.6\de-04 m .* exceeds the tolerance 1e-05 m; nothing written",
    ) as err:
        export_corrector(model, out)
    assert str(out) in str(err.value)
    assert out.read_bytes() == b"previous export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.onnx"]  # no temp, no sidecar


def test_checker_failure_writes_nothing(tmp_path, monkeypatch):
    model = make_corrector()
    real_graph = onnx_export.corrector_graph

    def broken_graph(*args, **kwargs):
        proto = real_graph(*args, **kwargs)
        proto.graph.node[-1].input[1] = "no_such_tensor"
        return proto

    monkeypatch.setattr(onnx_export, "corrector_graph", broken_graph)
    with pytest.raises(ModelFileError, match="fails onnx.checker .*nothing written"):
        export_corrector(model, tmp_path / "m.onnx")
    assert list(tmp_path.iterdir()) == []


def test_bad_options(tmp_path):
    model = make_corrector()
    with pytest.raises(ConfigError, match=r"\.onnx"):
        export_corrector(model, tmp_path / "m.bin")
    with pytest.raises(ConfigError, match="opset"):
        corrector_graph(model, opset=16)
    with pytest.raises(ConfigError, match="fold"):
        corrector_graph(model, fold="some")
    with pytest.raises(ConfigError, match="tolerance"):
        export_corrector(model, tmp_path / "m.onnx", tolerance=-1.0)
    with pytest.raises(ConfigError, match=r"device: must be auto, cpu or cuda\[:i\] \(gpu\)"):
        export_corrector(model, tmp_path / "m.onnx", device="gpu")
    bads = ({"opset": 13}, {"fold": "x"}, {"parity_margin": 0.0}, {"out": "m.pt"}, {"device": "x"})
    for bad in bads:
        with pytest.raises(ConfigError):
            ExportConfig(checkpoint="c.ckpt", **bad)
    assert list(tmp_path.iterdir()) == []


def test_parity_runs_on_the_device_asked_for(tmp_path):
    model = make_corrector(hidden=5)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    cpu = export_corrector(model, tmp_path / "cpu.onnx", parity_readings=1000)
    assert (cpu.parity.device, cpu.parity.provider) == ("cpu", "CPUExecutionProvider")
    auto = export_corrector(model, tmp_path / "auto.onnx", parity_readings=1000, device="auto")
    assert auto.parity.passed and auto.parity.device == (
        "cuda" if torch.cuda.is_available() else "cpu"
    )
    has_cuda_ep = "CUDAExecutionProvider" in ort.get_available_providers()
    assert auto.parity.provider == (
        "CUDAExecutionProvider" if has_cuda_ep else "CPUExecutionProvider"
    )
    assert json.loads(auto.sidecar.read_text())["parity"]["device"] == auto.parity.device
    # the model handed in stays where it was, with the same weights
    assert all(
        v.device.type == "cpu" and torch.equal(v, before[k]) for k, v in model.state_dict().items()
    )
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="device: torch sees no CUDA device"):
            export_corrector(model, tmp_path / "cuda.onnx", device="cuda")


@pytest.mark.gpu
def test_parity_on_cuda_keeps_the_tolerance(tmp_path):
    model = make_corrector()
    res = export_corrector(model, tmp_path / "m.onnx", device="cuda")
    assert res.parity.device == "cuda" and res.parity.max_abs_diff <= TOL


def test_reproducible_with_source_date_epoch(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert created_now() == "2023-11-14T22:13:20Z"
    model = make_corrector()
    a = export_corrector(model, tmp_path / "a.onnx", parity_readings=1000).path.read_bytes()
    b = export_corrector(model, tmp_path / "b.onnx", parity_readings=1000).path.read_bytes()
    assert a == b


def test_config_hash_sources(tmp_path):
    model = make_corrector()
    cfg_text = "model:\n  hidden: 20\nseed: 0\n"
    sha = hashlib.sha256(cfg_text.encode()).hexdigest()

    run = tmp_path / "sweep" / "model.hidden=20"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(cfg_text)
    save_corrector(model, run / "model.ckpt")
    assert config_hash(run / "model.ckpt") == (sha, "config.yaml")

    sweep = run.parent  # a sweep's best.ckpt: follow best.json to the run it copied
    save_corrector(model, sweep / "best.ckpt")
    (sweep / "best.json").write_text(json.dumps({"run": run.name}))
    assert config_hash(sweep / "best.ckpt") == (sha, f"{run.name}/config.yaml")

    bare = tmp_path / "bare"
    bare.mkdir()
    save_corrector(model, bare / "m.pt")
    assert config_hash(bare / "m.pt") == ("none", "none")

    hp = {"hidden": 20, "features": ["reading"], "seed": 0}
    torch.save({"hyper_parameters": hp, "range_corrector": model.payload()}, bare / "lit.ckpt")
    blob = json.dumps(hp, sort_keys=True)
    assert config_hash(bare / "lit.ckpt") == (
        hashlib.sha256(blob.encode()).hexdigest(),
        "hyper_parameters",
    )
    torch.save({"resolved_config": cfg_text, "range_corrector": model.payload()}, bare / "c.ckpt")
    assert config_hash(bare / "c.ckpt") == (sha, "checkpoint")

    values = corrector_metadata(model, checkpoint=run / "model.ckpt")
    assert values["config_hash"] == sha and values["checkpoint"] == "model.ckpt"


def test_metadata_encoding_round_trip():
    model = make_corrector(features=("reading", "beam_angle"))
    values = corrector_metadata(model, created="2024-01-01T00:00:00Z")
    props = encode_metadata(values)
    assert all(isinstance(v, str) for v in props.values())
    back = decode_metadata(props, "x.onnx")
    assert back["features"] == ("reading", "beam_angle") and back["hidden"] == 20
    assert back["range_max"] == 3.5 and back["val_mse"] is None and back["test_raw_mse"] == 3e-4
    assert back["info"]["unit"] == 2
    open_band = encode_metadata({"range_max": float("inf")})
    assert open_band == {"range_max": "inf"}
    with pytest.raises(ModelFileError, match="unknown metadata key"):
        encode_metadata({"colour": "red"})


def test_parity_inputs_are_deterministic_and_cover_other_features():
    model = make_corrector(features=("reading", "intensity"))
    a, b = parity_inputs(model, 5000, seed=3), parity_inputs(model, 5000, seed=3)
    assert np.array_equal(a, b) and a.dtype == np.float32 and a.shape == (5000, 2)
    assert a[:, 1].min() < 0.0 and a[:, 1].max() > 4000.0  # beyond the training range
    assert not np.array_equal(a, parity_inputs(model, 5000, seed=4))


def test_export_cli_module_does_not_import_heavy_things_at_import_time():
    import subprocess
    import sys

    code = (
        "import sys, json; import slam_ann_export.config, slam_ann_export.metadata;"
        "print(json.dumps([m for m in ('onnx', 'onnxruntime', 'lightning') if m in sys.modules]))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []


def test_open_band_exports_and_masks_only_zeros_and_nonfinite(tmp_path):
    model = make_corrector()
    model.info = CorrectorInfo(
        hidden=20,
        profile="lds01",
        range_min=0.0,
        range_max=float("inf"),
        train_mse=9e-5,
        test_mse=1e-4,
    )
    res = export_corrector(model, tmp_path / "open.onnx", parity_readings=10_000)
    assert res.metadata["range_max"] == "inf" and res.metadata["range_min"] == "0.0"
    x = parity_inputs(model, 10_000)
    assert x[:, 0].max() >= 1.25 * 3.45  # the training maximum stands in for an open band
    rc = OnnxRangeCorrector.from_onnx(res.path)
    r = np.array([0.0, 1.0, 10.0, np.inf, np.nan], np.float32)
    out = rc.correct(r)
    ref = model.correct(torch.from_numpy(r[:3])).numpy()
    assert out[0] == 0.0 and np.abs(out[1:3] - ref[1:3]).max() <= TOL
    assert out[3] == 0.0 and out[4] == 0.0


def test_config_hash_of_an_unreadable_checkpoint_is_an_error(tmp_path):
    # A load error must not read as "no config" (a hash that silently goes missing).
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelFileError, match="junk.ckpt: cannot read the checkpoint"):
        config_hash(tmp_path / "junk.ckpt")
    torch.save([1, 2], tmp_path / "list.ckpt")
    with pytest.raises(ModelFileError, match="checkpoint must be a dict, found list"):
        config_hash(tmp_path / "list.ckpt")
    save_corrector(make_corrector(), tmp_path / "best.ckpt")
    (tmp_path / "best.json").write_text("{unclosed")
    with pytest.raises(ModelFileError, match="best.json: cannot read"):
        config_hash(tmp_path / "best.ckpt")
