"""Pipeline stage markers: one that cannot be trusted means "run the stage again", never a crash."""

from __future__ import annotations

import json
import logging

import pytest

from slam_ann_training.stages import StageRunner


def _runner(tmp_path):
    return StageRunner(tmp_path, force=False, show_progress=False)


def _stage(calls):
    def fn():
        calls.append(1)
        return {"paths": [], "value": 1}

    return fn


@pytest.mark.parametrize(
    "content, why",
    [
        (b"[1, 2]", "a JSON list, not an object"),
        (b"\xff\xfe\x00\x01", "not UTF-8"),
        (b"{broken", "not JSON"),
        (
            b'{"version": 1, "stage": "calibrate", "fingerprint": "x", "paths": [],'
            b' "compute_s": 1}',
            "no 'outputs'",
        ),
        (
            b'{"version": 1, "stage": "calibrate", "fingerprint": "x", "paths": [1], "outputs": {},'
            b' "compute_s": 1}',
            "'paths' must be a list of strings",
        ),
        (
            b'{"version": 1, "stage": "sweep", "fingerprint": "x", "paths": [], "outputs": {},'
            b' "compute_s": 1}',
            "not the marker of stage calibrate",
        ),
    ],
)
def test_an_unusable_marker_reruns_the_stage_with_a_warning(tmp_path, caplog, content, why):
    calls: list[int] = []
    first = _runner(tmp_path)
    first.run("calibrate", {"a": 1}, _stage(calls))
    first.close()
    marker = tmp_path / "stages" / "calibrate.json"
    assert json.loads(marker.read_text())["outputs"] == {"paths": [], "value": 1}
    marker.write_bytes(content)
    again = _runner(tmp_path)
    with caplog.at_level(logging.WARNING, logger="slam_ann_training.stages"):
        rec = again.run("calibrate", {"a": 1}, _stage(calls))
    again.close()
    assert calls == [1, 1] and not rec.skipped
    assert any(why in r.getMessage() and "calibrate.json" in r.getMessage() for r in caplog.records)
    assert json.loads(marker.read_text())["stage"] == "calibrate"  # rewritten, usable again


def test_a_good_marker_skips_the_stage(tmp_path):
    calls: list[int] = []
    for _ in range(2):
        r = _runner(tmp_path)
        rec = r.run("calibrate", {"a": 1}, _stage(calls))
        r.close()
    assert calls == [1] and rec.skipped and rec.outputs == {"paths": [], "value": 1}
