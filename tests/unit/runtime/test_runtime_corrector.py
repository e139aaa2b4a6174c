"""slam_ann.runtime.OnnxRangeCorrector: torch-free import, masking, dtype/shape, bad model files."""

import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper

from slam_ann.errors import ConfigError, MissingDependencyError, ModelFileError, ShapeError
from slam_ann.runtime import REQUIRED_KEYS, OnnxRangeCorrector, resolve_providers, session_options
from slam_ann.runtime import corrector as runtime_corrector
from slam_ann.runtime import metadata as runtime_metadata
from slam_ann.runtime.metadata import encode_metadata
from slam_ann.sensor import corrector as torch_corrector
from slam_ann.sensor.apply import correct_ranges
from slam_ann.sensor.corrector import CorrectorInfo, save_corrector
from slam_ann_export.metadata import corrector_metadata
from slam_ann_export.onnx_export import corrector_graph, export_corrector

BAND = (0.12, 3.5)  # m, the LDS-01 valid band
TOL = 1e-5  # m, the export's parity bound: what the runtime promises against torch
B = 360


def make_corrector(hidden=20, features=("reading",), seed=0):
    """A torch corrector shaped like a trained one (LM puts |W1| ~ 15..40 on [-1, 1] inputs,
    small output weights), normalised over the LDS-01 band, in float32 as load_corrector gives."""
    g = torch.Generator().manual_seed(seed)
    info = CorrectorInfo(
        hidden=hidden,
        features=tuple(features),
        profile="lds01",
        range_min=BAND[0],
        range_max=BAND[1],
        train_mse=9e-5,
        test_mse=1e-4,
    )
    m = torch_corrector.RangeCorrector(hidden, features, info=info)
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


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """{"plain": (torch model, onnx path), "features": (...)} exported once per module."""
    folder = tmp_path_factory.mktemp("models")
    out = {}
    for name, feats in (
        ("plain", ("reading",)),
        ("features", ("reading", "beam_angle", "intensity")),
    ):
        m = make_corrector(features=feats, seed=len(feats))
        out[name] = (m, export_corrector(m, folder / f"{name}.onnx", parity_readings=2000).path)
    return out


def scan_with_specials(rng, T=None):
    """Readings over and beyond the band with 0.0, out-of-band, NaN and +-inf entries."""
    shape = (B,) if T is None else (T, B)
    r = rng.uniform(0.0, 4.5, shape).astype(np.float32)
    flat = r.reshape(-1)
    flat[:10] = [0.0, 0.05, BAND[0], BAND[1], 3.6, np.nan, np.inf, -np.inf, -1.0, 100.0]
    return r


def test_import_leaves_torch_and_onnxruntime_out_and_runs_without_torch(models):
    code = (
        "import sys, json; import slam_ann.runtime;"
        "from slam_ann.runtime import OnnxRangeCorrector;"
        "print(json.dumps(sorted(m for m in ('torch', 'onnxruntime', 'onnx', 'lightning') "
        "if m in sys.modules)))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []
    # The robot: torch cannot even be imported, and the model still loads and corrects.
    path = models["plain"][1]
    code = (
        "import sys, json; sys.modules['torch'] = None; import numpy as np;"
        "from slam_ann.runtime import OnnxRangeCorrector;"
        f"rc = OnnxRangeCorrector.from_onnx({str(path)!r});"
        "r = np.linspace(0, 4, 41, dtype=np.float32);"
        "print(json.dumps([float(v) for v in rc.correct(r)]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    here = OnnxRangeCorrector.from_onnx(path).correct(np.linspace(0, 4, 41, dtype=np.float32))
    assert np.array_equal(np.asarray(json.loads(r.stdout), np.float32), here)


def test_library_constants_match_the_torch_side():
    assert runtime_metadata.FEATURES == torch_corrector.FEATURES
    assert runtime_metadata.FORMAT == torch_corrector.FORMAT


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("T", [None, 7])
def test_correct_matches_torch_masks_invalid_and_keeps_dtype_shape(models, dtype, T):
    model, path = models["plain"]
    rc = OnnxRangeCorrector.from_onnx(path)
    r = scan_with_specials(np.random.default_rng(3), T).astype(dtype)
    out = rc.correct(r)
    assert out.shape == r.shape and out.dtype == r.dtype
    valid = (r > 0) & (r >= BAND[0]) & (r <= BAND[1]) & np.isfinite(r)
    assert valid.sum() > 0.6 * r.size and (~valid).sum() >= 9
    assert np.array_equal(rc.valid_mask(r), valid)
    ref = model.correct(torch.from_numpy(r.astype(np.float32))).numpy()
    assert np.abs(out[valid] - ref[valid]).max() <= TOL
    assert np.any(np.abs(out[valid] - r[valid]) > 1e-3)  # it does correct something
    finite_invalid = ~valid & np.isfinite(r)
    assert np.array_equal(out[finite_invalid], r[finite_invalid])  # unchanged, bit for bit
    assert np.all(out[~np.isfinite(r)] == 0.0)  # NaN / inf -> invalid
    assert not np.shares_memory(out, r)


def test_one_reading_empty_scan_and_repeated_sizes(models):
    rc = OnnxRangeCorrector.from_onnx(models["plain"][1])
    one = np.array([1.0], np.float32)
    assert rc.correct(one).shape == (1,) and rc.correct(one)[0] != 1.0
    assert rc.correct(np.zeros(0, np.float32)).shape == (0,)
    rng = np.random.default_rng(0)
    scans = {n: rng.uniform(0.2, 3.4, n).astype(np.float32) for n in (3, 5, 8, 13, 21, 34, B)}
    first = {n: rc.correct(s) for n, s in scans.items()}
    for n, s in reversed(list(scans.items())):  # buffers are evicted and rebuilt
        assert np.array_equal(rc.correct(s), first[n])
    assert len(rc._buffers) <= runtime_corrector.BUFFER_CACHE_SIZE
    assert np.array_equal(first[5], rc.predict(scans[5][:, None]))


def test_bad_ranges_are_refused(models):
    rc = OnnxRangeCorrector.from_onnx(models["plain"][1])
    with pytest.raises(ShapeError, match="float array"):
        rc.correct(np.ones(B, dtype=np.int32))
    with pytest.raises(ShapeError, match="float array"):
        rc.correct(np.float32(1.0))
    with pytest.raises(ShapeError, match=r"\(M, 1\)"):
        rc.predict(np.ones((4, 2), np.float32))


def test_extra_features_follow_the_column_order(models):
    model, path = models["features"]
    rc = OnnxRangeCorrector.from_onnx(path)
    assert rc.features == ("reading", "beam_angle", "intensity") and rc.num_inputs == 3
    rng = np.random.default_rng(1)
    r = rng.uniform(0.2, 3.4, (4, B)).astype(np.float32)
    angles = np.deg2rad(np.arange(B, dtype=np.float64))
    inten = rng.uniform(0, 4000, (4, B)).astype(np.float32)
    out = rc.correct(r, angles=angles, intensities=inten)
    ref = model.correct(
        torch.from_numpy(r), torch.from_numpy(angles.astype(np.float32)), torch.from_numpy(inten)
    ).numpy()
    assert np.abs(out - ref).max() <= TOL
    swapped = rc.correct(r, angles=angles[::-1].copy(), intensities=inten)
    assert np.abs(swapped - out).max() > 1e-4  # the angle column is really used
    with pytest.raises(ShapeError, match="intensities"):
        rc.correct(r, angles=angles)
    with pytest.raises(ShapeError, match=r"angles of shape \(359,\)"):
        rc.correct(r, angles=angles[:-1], intensities=inten)


def test_info_and_session_settings(models):
    rc = OnnxRangeCorrector.from_onnx(models["plain"][1])
    assert rc.hidden == 20 and rc.features == ("reading",)
    assert (rc.range_min, rc.range_max) == BAND
    assert rc.info["profile"] == "lds01" and rc.info["train_mse"] == 9e-5
    assert rc.info["test_mse"] == 1e-4 and rc.info["val_mse"] is None
    assert set(REQUIRED_KEYS) <= set(rc.info)
    assert rc.info["info"]["hidden"] == 20  # the full CorrectorInfo as JSON
    assert rc.providers == ["CPUExecutionProvider"]
    so = session_options(1)
    assert (so.intra_op_num_threads, so.inter_op_num_threads) == (1, 1)
    assert "H=20" in repr(rc)


def test_providers():
    import onnxruntime as ort

    assert resolve_providers(None) == resolve_providers("cpu") == ["CPUExecutionProvider"]
    has_cuda = "CUDAExecutionProvider" in ort.get_available_providers()
    assert resolve_providers("auto")[0] == (
        "CUDAExecutionProvider" if has_cuda else "CPUExecutionProvider"
    )
    if not has_cuda:
        with pytest.raises(MissingDependencyError, match="onnxruntime-gpu"):
            resolve_providers("cuda")
    with pytest.raises(ConfigError, match="providers must be"):
        resolve_providers("tpu")
    with pytest.raises(ConfigError, match="not available"):
        resolve_providers(["NoSuchExecutionProvider"])
    with pytest.raises(ConfigError, match="threads"):
        session_options(0)
    # the apps' device values, one resolver (slam_ann.device) for both spellings
    from slam_ann.device import resolve_providers as device_providers

    assert resolve_providers("AUTO") == device_providers("auto")
    assert device_providers("cuda:1", available=["CUDAExecutionProvider"]) == [
        ("CUDAExecutionProvider", {"device_id": 1}),
        "CPUExecutionProvider",
    ]


def test_old_runtime_name_still_imports_with_a_deprecation_warning():
    for module in ("slam_ann.runtime", "slam_ann.runtime.corrector"):
        with pytest.warns(DeprecationWarning, match="now OnnxRangeCorrector") as seen:
            exec(f"from {module} import RangeCorrector as old", globals(), scope := {})
        # (a package's `from` import looks the name up twice; the default filter shows it once)
        assert {w.category for w in seen} == {DeprecationWarning}
        assert scope["old"] is OnnxRangeCorrector
    with pytest.raises(ImportError):
        exec("from slam_ann.runtime import NoSuchName", {}, {})


@pytest.mark.gpu
def test_cuda_provider_gives_the_cpu_numbers(models):
    pytest.importorskip("onnxruntime")
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers():
        pytest.skip("onnxruntime has no CUDA provider (pip install onnxruntime-gpu)")
    path = models["plain"][1]
    r = scan_with_specials(np.random.default_rng(5), 10)
    cpu = OnnxRangeCorrector.from_onnx(path).correct(r)
    gpu = OnnxRangeCorrector.from_onnx(path, providers="cuda")
    assert gpu.providers[0] == "CUDAExecutionProvider"
    assert np.abs(gpu.correct(r) - cpu).max() <= TOL


def test_torch_pipeline_and_onnx_give_the_same_numbers(models, tmp_path):
    """sensor.apply.correct_ranges: a checkpoint through torch, an .onnx through onnxruntime."""
    model, onnx_path = models["plain"]
    ckpt = save_corrector(model, tmp_path / "model.pt")
    r = scan_with_specials(np.random.default_rng(9), 20)
    r[~np.isfinite(r)] = 0.0  # a ScanLog holds finite ranges
    angles = np.deg2rad(np.arange(B, dtype=np.float64))
    a = correct_ranges(r, angles, ckpt)
    b = correct_ranges(r, angles, onnx_path)
    assert a.shape == b.shape == r.shape and b.dtype == np.float32
    assert np.abs(a - b).max() <= TOL


# ---------------------------------------------------------------------------- bad model files
def _props(**override):
    m = make_corrector()
    values = corrector_metadata(m)
    values.update(override)
    return encode_metadata({k: v for k, v in values.items() if v is not None})


def _tiny(
    tmp_path,
    name,
    in_shape=("batch", 1),
    out_shape=("batch", 1),
    in_type=TensorProto.FLOAT,
    in_name="ranges",
    out_name="corrected",
    props=None,
):
    """A valid ONNX graph (reshape, matmul with ones, cast) with the I/O we want to test."""
    F = in_shape[-1]
    np_type = np.float64 if in_type == TensorProto.DOUBLE else np.float32
    nodes = [
        helper.make_node("Reshape", [in_name, "shape"], ["flat"]),
        helper.make_node("MatMul", ["flat", "ones"], ["sum"]),
        helper.make_node("Cast", ["sum"], ["cast"], to=TensorProto.FLOAT),
        helper.make_node("Reshape", ["cast", "oshape"], [out_name]),
    ]
    inits = [
        numpy_helper.from_array(np.array([-1, F], np.int64), "shape"),
        numpy_helper.from_array(np.ones((F, 1), np_type), "ones"),
        numpy_helper.from_array(
            np.array([-1 if isinstance(d, str) else d for d in out_shape], np.int64), "oshape"
        ),
    ]
    graph = helper.make_graph(
        nodes,
        "t",
        [helper.make_tensor_value_info(in_name, in_type, list(in_shape))],
        [helper.make_tensor_value_info(out_name, TensorProto.FLOAT, list(out_shape))],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, _props() if props is None else props)
    onnx.checker.check_model(model, full_check=True)
    path = tmp_path / f"{name}.onnx"
    onnx.save(model, path)
    return path


def test_a_valid_tiny_graph_loads(tmp_path):
    rc = OnnxRangeCorrector.from_onnx(_tiny(tmp_path, "ok"))
    assert rc.correct(np.array([1.0, 0.0], np.float32)).tolist() == [1.0, 0.0]


@pytest.mark.parametrize(
    "case, kwargs, match",
    [
        ("rank3", {"in_shape": ("batch", 1, 1)}, r"shape \['batch', 1, 1\] \(rank 3\)"),
        ("width", {"in_shape": ("batch", 2)}, r"2 feature column\(s\) but the metadata lists 1"),
        ("fixed", {"in_shape": (360, 1), "out_shape": (360, 1)}, "fixed batch size 360"),
        ("double", {"in_type": TensorProto.DOUBLE}, r"type tensor\(double\), expected float32"),
        ("name", {"in_name": "x"}, r"expected one input 'ranges'.*found inputs \['x'\]"),
        ("outname", {"out_name": "y"}, r"outputs \['y'\]"),
        ("outwidth", {"out_shape": ("batch", 2)}, r"output 'corrected' has shape \['batch', 2\]"),
    ],
)
def test_wrong_io_is_refused_naming_file_and_problem(tmp_path, case, kwargs, match):
    path = _tiny(tmp_path, case, **kwargs)
    with pytest.raises(ModelFileError, match=match) as err:
        OnnxRangeCorrector.from_onnx(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "props, match",
    [
        ({k: v for k, v in _props().items() if k != "config_hash"}, r"lacks \['config_hash'\]"),
        ({}, r"lacks \['format', 'format_version', 'features'"),
        (_props(format="other"), "not a slam-ann range corrector"),
        (_props(format_version=99), "newer than this slam-ann reads"),
        (_props(features=("speed",)), "features='speed'"),
        ({**_props(), "hidden": "twenty"}, "hidden='twenty' is not an integer"),
        (_props(range_min=3.0, range_max=1.0), "0 <= range_min < range_max"),
    ],
)
def test_missing_or_bad_metadata_is_refused(tmp_path, props, match):
    path = _tiny(tmp_path, "meta", props=props)
    with pytest.raises(ModelFileError, match=match):
        OnnxRangeCorrector.from_onnx(path)


def test_missing_and_non_onnx_files(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        OnnxRangeCorrector.from_onnx(tmp_path / "nope.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not a protobuf" * 10)
    with pytest.raises(ModelFileError, match="cannot load as an ONNX model"):
        OnnxRangeCorrector.from_onnx(junk)
    # a real corrector graph whose metadata was stripped
    proto = corrector_graph(make_corrector())
    with pytest.raises(ModelFileError, match="lacks"):
        OnnxRangeCorrector.from_bytes(proto.SerializeToString(), source="stripped")


def _with_initializer(src, dst, name, array):
    """``src`` saved as ``dst`` with initializer ``name`` replaced by ``array`` (no checks)."""
    model = onnx.load(src)
    init = next(i for i in model.graph.initializer if i.name == name)
    init.CopyFrom(numpy_helper.from_array(array, name))
    onnx.save(model, dst)
    return dst


@pytest.mark.parametrize(
    "name, array, match",
    [
        ("b1", np.zeros(3, np.float32), r"fails on a probe of readings \[1.0, .*\] m .*bias shape"),
        ("b2", np.full(1, np.nan, np.float32), r"gave non-finite corrections \[nan, nan\]"),
    ],
)
def test_a_corrupted_model_is_refused_when_loaded_naming_the_model_file(
    models, tmp_path, name, array, match
):
    # Loading succeeds for both; without the probe the first scan fails (or turns NaN).
    bad = _with_initializer(models["plain"][1], tmp_path / f"bad_{name}.onnx", name, array)
    with pytest.raises(ModelFileError, match=match) as err:
        OnnxRangeCorrector.from_onnx(bad)
    msg = str(err.value)
    assert msg.startswith(f"{bad}: ") and "\n" not in msg
    with pytest.raises(ModelFileError, match=match) as err:
        OnnxRangeCorrector.from_bytes(bad.read_bytes(), source="robot.onnx")
    assert str(err.value).startswith("robot.onnx: ")


def test_a_model_whose_output_breaks_its_declared_shape_is_refused(tmp_path):
    # Declared [batch, 1], but the graph reshapes [n, 1] to [1, n] from the input's run-time
    # shape: no loader check can see it, the probe of two readings does.
    nodes = [
        helper.make_node("Shape", ["ranges"], ["s"]),
        helper.make_node("Gather", ["s", "swap"], ["s_t"]),
        helper.make_node("Reshape", ["ranges", "s_t"], ["corrected"]),
    ]
    graph = helper.make_graph(
        nodes,
        "t",
        [helper.make_tensor_value_info("ranges", TensorProto.FLOAT, ["batch", 1])],
        [helper.make_tensor_value_info("corrected", TensorProto.FLOAT, ["batch", 1])],
        [numpy_helper.from_array(np.array([1, 0], np.int64), "swap")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, _props())
    bad = tmp_path / "transposed.onnx"
    onnx.save(model, bad)
    with pytest.raises(ModelFileError) as err:
        OnnxRangeCorrector.from_onnx(bad)
    msg = str(err.value)
    assert msg.startswith(f"{bad}: ") and "\n" not in msg
    assert "gave 'corrected' float32 of shape [1, 2], expected float32 [2, 1]" in msg


def test_metadata_that_is_not_utf8_is_a_model_file_error(models, tmp_path):
    # onnxruntime loads the file, then decoding its metadata raised UnicodeDecodeError
    data = models["plain"][1].read_bytes()
    assert b'"lds01"' in data
    bad = tmp_path / "flipped.onnx"
    bad.write_bytes(data.replace(b'"lds01"', b'"lds\xff1"', 1))
    with pytest.raises(ModelFileError, match="metadata or I/O names are not UTF-8: byte 0xff") as e:
        OnnxRangeCorrector.from_onnx(bad)
    assert str(e.value).startswith(str(bad)) and "\n" not in str(e.value)
