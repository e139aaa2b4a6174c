"""slam-ann-sweep-summary on a fabricated sweep folder: table, plot, best.ckpt, failed runs."""

import csv
import json

import pytest

from slam_ann.errors import DataError, LogFormatError
from slam_ann_training.sweep import summarise
from slam_ann_training.sweep_summary import main


def _run(folder, hidden, test, heldout, raw=2.8e-4):
    d = folder / f"model.hidden={hidden}"
    d.mkdir(parents=True)
    (d / ".hydra").mkdir()
    m = {
        "hidden": hidden,
        "optim": "lm",
        "seed": 0,
        "epochs": 12,
        "stop_reason": "max_fail",
        "fit_time_s": 0.5,
        "test": {"raw_mse": raw, "corrected_mse": test, "n": 100},
        "heldout": {"raw_mse": raw, "corrected_mse": heldout, "n": 50},
        "val": {"raw_mse": raw, "corrected_mse": test, "n": 100},
        "noise_floor": {"test": 9.6e-5, "test_ratio": test / 9.6e-5},
    }
    (d / "metrics.json").write_text(json.dumps(m))
    (d / "model.ckpt").write_bytes(f"ckpt {hidden}".encode())
    return d


def test_summary_picks_smallest_test_error_and_flags_a_grid_memoriser(tmp_path):
    _run(tmp_path, 5, 1.2e-4, 1.1e-4)
    _run(tmp_path, 10, 9.8e-5, 9.7e-5)
    _run(tmp_path, 60, 3e-6, 4e-4)  # memorised the 0.1 m grid: perfect on test, bad between
    failed = tmp_path / "model.hidden=0"
    failed.mkdir()
    (failed / "failed.json").write_text(json.dumps({"error": "ConfigError: model.hidden"}))
    (tmp_path / "model.hidden=15" / ".hydra").mkdir(parents=True)  # interrupted
    s = summarise(tmp_path)
    assert s["best"]["hidden"] == 60 and s["best_by_heldout"] == "model.hidden=10"
    assert "memorised the calibration grid" in s["message"]
    assert (s["finished"], s["failed"], s["incomplete"]) == (3, 1, 1)
    assert (tmp_path / "best.ckpt").read_bytes() == b"ckpt 60"
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [r["hidden"] for r in rows] == ["0", "5", "10", "15", "60"]  # by width, not by name
    assert rows[0]["status"] == "failed" and rows[3]["status"] == "incomplete"
    assert float(rows[2]["test_corrected_mse"]) == pytest.approx(9.8e-5)
    assert (tmp_path / "mse_vs_hidden.png").stat().st_size > 5_000
    assert (tmp_path / "summary.md").read_text().count("\n| ") == 5
    s2 = summarise(tmp_path, select="heldout")
    assert s2["best"]["hidden"] == 10 and (tmp_path / "best.ckpt").read_bytes() == b"ckpt 10"


def test_summary_errors_and_cli_exit_codes(tmp_path, capsys):
    with pytest.raises(LogFormatError, match="not found"):
        summarise(tmp_path / "nope")
    (tmp_path / "model.hidden=5").mkdir()
    (tmp_path / "model.hidden=5" / "failed.json").write_text('{"error": "boom"}')
    with pytest.raises(DataError, match=r"no finished run .*\(1 failed"):
        summarise(tmp_path)
    assert main([str(tmp_path / "nope")]) == 1
    assert "error:" in capsys.readouterr().err
    _run(tmp_path, 20, 1e-4, 1e-4)
    assert main([str(tmp_path)]) == 0
    assert "best by test error: model.hidden=20" in capsys.readouterr().out
