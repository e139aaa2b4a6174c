"""The apps' error boundary: one ``error:`` line for any exception, tracebacks on request."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

import pytest
import torch

from slam_ann.cli import common
from slam_ann.cli.common import (
    Terminated,
    activity,
    cli_entry,
    error_line,
    interrupt_handlers,
    resolve_device,
    run_app,
    take_verbose,
)
from slam_ann.errors import ConfigError, LogFormatError, SlamAnnError
from slam_ann.io.atomic import OutputError, check_output_file, check_output_folder


def test_error_line_is_one_line_for_every_kind_of_exception():
    assert (
        error_line(LogFormatError("a.bag: bad\n  second line")) == "error: a.bag: bad second line"
    )
    try:
        {}["outputs"]
    except KeyError as err:
        line = error_line(err)
    # An unexpected exception names its type, message and where in this project it came from.
    assert line.startswith("error: KeyError: 'outputs' (at test_cli_boundary.py:")
    assert "verbose=true" in line and "\n" not in line
    assert error_line(PermissionError(13, "Permission denied", "/x/y")) == (
        "error: /x/y: Permission denied (PermissionError)"
    )
    assert error_line(KeyboardInterrupt()) == (
        "error: interrupted; rerun the same command to run it again (nothing half-written is kept)"
    )


def test_run_app_turns_any_exception_into_one_line_and_status_1(capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)

    @run_app
    def task(cfg):
        raise ValueError("the log has no ground-truth poses")

    with pytest.raises(SystemExit) as stop:
        task(None)
    assert stop.value.code == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ValueError: the log has no")


def test_run_app_shows_the_traceback_under_hydra_full_error(monkeypatch):
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")

    @run_app
    def task(cfg):
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        task(None)


@pytest.mark.parametrize(
    "sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_a_signal_ends_the_app_in_one_line_naming_its_stage(sig, status, capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr(sys, "argv", ["slam-ann-pipeline"])
    cleaned = []

    @run_app
    def task(cfg):
        with activity("stage sweep"):
            try:
                os.kill(os.getpid(), sig)
                time.sleep(10)  # not reached: the handler raises as soon as the kill returns
            finally:
                cleaned.append(sig)  # finally blocks (atomic writes' cleanup) run, as on Ctrl-C

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with pytest.raises(SystemExit) as stop:
        cli_entry(rerun="rerun the same command to resume")(lambda: task(None))()
    assert stop.value.code == status and cleaned == [sig]
    assert capsys.readouterr().err == (
        f"error: slam-ann-pipeline interrupted by {sig.name} during stage sweep; rerun the same "
        "command to resume\n"
    )
    assert {s: signal.getsignal(s) for s in before} == before  # the handlers are put back


def test_sigterm_is_a_keyboard_interrupt_that_except_exception_lets_through():
    with pytest.raises(Terminated) as caught, interrupt_handlers():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)
        except Exception:  # noqa: BLE001 - what the apps' own handlers catch
            pytest.fail("SIGTERM was caught as an Exception")
    assert isinstance(caught.value, KeyboardInterrupt) and caught.value.signum == signal.SIGTERM
    assert error_line(caught.value).startswith("error: interrupted by SIGTERM; rerun")


def test_take_verbose_removes_the_switch_before_hydra_parses():
    assert take_verbose(["a=1", "verbose=true", "b=2"]) == (["a=1", "b=2"], True)
    assert take_verbose(["+verbose=False"]) == ([], False)
    assert take_verbose(["a=1"]) == (["a=1"], None)


def _slam_in_process(args: list[str], cwd: Path) -> tuple[int, str]:
    from slam_ann.cli.slam import main

    err = io.StringIO()
    root = logging.getLogger()
    handlers, argv, old = list(root.handlers), sys.argv, os.getcwd()
    sys.argv = ["slam-ann-slam", *args]
    os.chdir(cwd)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            main()
        code = 0
    except SystemExit as stop:
        code = int(stop.code)
    finally:
        sys.argv, root.handlers[:] = argv, handlers
        os.chdir(old)
    return code, err.getvalue()


def test_hydra_compose_error_is_one_line_naming_key_and_value(tmp_path, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    code, err = _slam_in_process(["input=x.clf", "slam.particles=abc"], tmp_path)
    assert code == 1 and err == "error: slam.particles: not a valid integer (abc)\n"
    code, err = _slam_in_process(["input=x.clf", "slam=nosuch"], tmp_path)
    assert code == 1
    assert err.startswith("error: slam: no such option (nosuch); choose one of gmapping")
    assert os.environ.get("HYDRA_FULL_ERROR") is None  # the switch is put back


@pytest.mark.parametrize("how", ["verbose", "env"])
def test_verbose_or_hydra_full_error_prints_the_traceback_too(tmp_path, monkeypatch, how):
    args = ["input=x.clf", "slam.particles=abc"]
    if how == "verbose":
        monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
        args.append("verbose=true")
    else:
        monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    code, err = _slam_in_process(args, tmp_path)
    assert code == 1 and "Traceback" in err
    assert err.splitlines()[-1] == "error: slam.particles: not a valid integer (abc)"


def test_resolve_device_checks_before_any_work():
    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ConfigError, match=r"device: must be auto, cpu or cuda\[:i\] \(gpu\)"):
        resolve_device("gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda")


def test_output_checks_create_nothing(tmp_path):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        check_output_folder(a_file)
    with pytest.raises(OutputError, match=r"out: cannot create the folder: .*f is a file"):
        check_output_folder(a_file / "sub" / "deeper")
    with pytest.raises(OutputError, match="output: is a folder, not a file"):
        check_output_file(tmp_path, "output")
    assert check_output_folder(tmp_path / "new" / "run") == tmp_path / "new" / "run"
    assert check_output_file(tmp_path / "new" / "m.onnx") == tmp_path / "new" / "m.onnx"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # no folder, no probe left
    assert issubclass(OutputError, SlamAnnError)


def test_run_folder_check_exits_with_one_line(tmp_path, capsys):
    from omegaconf import OmegaConf

    a_file = tmp_path / "f"
    a_file.write_text("x")
    cfg = OmegaConf.create({"hydra": {"run": {"dir": str(a_file)}}})
    with pytest.raises(SystemExit) as stop:
        common.RunFolderCheck().on_run_start(cfg)
    assert stop.value.code == 1
    assert capsys.readouterr().err == f"error: out: exists and is not a folder ({a_file})\n"


def test_malformed_reports_are_named_not_key_errors(tmp_path):
    from slam_ann.cli.evaluate_summary import collect
    from slam_ann.eval.report import Report

    job = tmp_path / "0_run"
    job.mkdir()
    report = {"schema": "slam_ann.eval.report/1", "conditions": {"with": {"trials": [{}]}}}
    (job / "report.json").write_text(json.dumps(report))
    with pytest.raises(LogFormatError, match=r"report.json: not a slam-ann report \(KeyError"):
        Report.read(job)
    rows = collect(tmp_path)
    assert [(r["job"], r["status"]) for r in rows] == [("0_run", "failed")]
    assert rows[0]["error"].startswith("malformed report.json (KeyError: 'mapscore')")
    (job / "report.json").write_bytes(b"\xff\xfe")
    with pytest.raises(LogFormatError, match="cannot read the report"):
        Report.read(job)
