"""What every Hydra app shares: schema registration, config -> dataclass, one-line errors.

The error boundary has two layers. ``run_app`` wraps the task (the body Hydra calls with the
composed config); ``cli_entry`` wraps the console entry point, around Hydra itself, so that what
fails before the task runs (an override Hydra cannot parse or compose, a run folder it cannot
create) is reported the same way: one line ``error: <file or field>: <what> (<value>)`` on
stderr and exit status 1, whatever the exception. ``verbose=true`` on the command line (taken
off before Hydra sees it) or ``HYDRA_FULL_ERROR=1`` shows the traceback as well.

Interruptions go through the same boundary. ``cli_entry`` turns SIGTERM into ``Terminated`` (a
``KeyboardInterrupt``), so a ``kill`` unwinds like Ctrl-C: ``finally`` blocks run and every
``slam_ann.io.atomic`` write in progress removes its temporary. The app then prints one line,
``error: <app> interrupted by SIGINT|SIGTERM[ during <activity>]; rerun the same command to ...``
(``activity`` names what was running, e.g. a pipeline stage), and exits with 128 + the signal's
number: 130 for SIGINT, 143 for SIGTERM (the shells' convention). SIGKILL cannot be caught; what
protects a run from it is that every output is renamed into place whole (``atomic_path``) and a
resumed run trusts only those (``slam_ann_training.stages``).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import re
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

from slam_ann.device import resolve_device  # noqa: F401 - re-exported: the apps import it here
from slam_ann.errors import SlamAnnError
from slam_ann.io.atomic import check_output_folder
from slam_ann.typed_config import frozen_object, mutable_schema

T = TypeVar("T")
log = logging.getLogger("slam_ann")


def register_schema(name: str, schema: type, group: str | None = None) -> None:
    """Register a (frozen) dataclass as a structured-config schema in Hydra's ConfigStore.

    A primary config lists ``name`` first in its defaults, so a typo or a wrong type in any
    override fails at compose time; ``__post_init__`` checks run in ``to_object``. What is stored
    is the schema's mutable mirror (``slam_ann.typed_config.mutable_schema``): OmegaConf makes a
    node built from a frozen dataclass read-only, and Hydra must merge group options into it.
    """
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(
        name=name, group=group, node=OmegaConf.structured(mutable_schema(schema))
    )


def to_object(cfg: DictConfig) -> Any:
    """The composed config as its schema's frozen dataclass instance (validation runs here)."""
    return frozen_object(OmegaConf.to_object(cfg))


def deprecated_key(old: str, new: str, app: str) -> None:
    """Say on one stderr line that ``old=`` on ``app``'s command line is now ``new=``.

    A ``FutureWarning`` (the category for deprecations aimed at users), so ``-W`` and
    ``PYTHONWARNINGS`` filter it as any warning; it names the command line, not a source line.
    """
    warnings.warn_explicit(
        f"{old}= is deprecated, use {new}= (same value)", FutureWarning, filename=app, lineno=0
    )


# ---------------------------------------------------------------------------------------------
# The error boundary

#: ``verbose=<bool>`` on the command line asks for tracebacks; it is taken off before Hydra
#: parses the overrides (no schema declares it: it is about the app, not the run).
_VERBOSE_ARG = re.compile(r"^\+{0,2}verbose=(?P<v>[^=]*)$", re.IGNORECASE)
_TRUE = ("true", "1", "yes", "on")
#: Where the frames of this project live, to name where an unexpected exception came from.
_OWN_PACKAGES = ("slam_ann", "training", "export")


class _Boundary:
    """The running app's error state: ``verbose`` (None: read the environment), ``started``
    (the task body runs; an ``OSError`` before it comes from Hydra creating the run folder),
    ``activity`` (what runs now, for the interrupt line: ``stage sweep``) and ``rerun`` (what
    running the same command again does, for the same line)."""

    verbose: bool | None = None
    started: bool = False
    activity: str | None = None
    rerun: str | None = None


_state = _Boundary()


def _env_verbose() -> bool:
    # Hydra's own switch, read as Hydra reads it.
    return os.environ.get("HYDRA_FULL_ERROR") == "1"


def _is_verbose() -> bool:
    return _env_verbose() if _state.verbose is None else _state.verbose


def take_verbose(args: list[str]) -> tuple[list[str], bool | None]:
    """Split ``verbose=<bool>`` off the command-line ``args``; returns ``(rest, verbose)`` with
    ``verbose`` None when it was not given."""
    rest, verbose = [], None
    for arg in args:
        m = _VERBOSE_ARG.match(arg)
        if m:
            verbose = m["v"].strip("'\"").lower() in _TRUE
        else:
            rest.append(arg)
    return rest, verbose


def one_line(text: object) -> str:
    """``text`` on one line: every run of whitespace that holds a line break becomes a space."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


def _first_line(text: object) -> str:
    return str(text).strip().split("\n", 1)[0].strip()


def _origin(err: BaseException) -> str:
    # The innermost frame in this project (else the innermost frame): where to start looking.
    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return "unknown location"
    own = [f for f in frames if any(f"/{p}/" in f.filename for p in _OWN_PACKAGES)]
    frame = (own or frames)[-1]
    parts = Path(frame.filename).parts
    for i, part in enumerate(parts):
        if part in _OWN_PACKAGES:
            return f"{'/'.join(parts[i:])}:{frame.lineno}"
    return f"{Path(frame.filename).name}:{frame.lineno}"


# OmegaConf's ValidationError names the key (full_key) but gives the bad value and the wanted
# type only inside its message, so the message is matched for them.
_CONVERT = re.compile(
    r"Value '(?P<value>.*)' of type '(?P<type>[^']+)' could not be converted to (?P<to>\w+)"
)


def _describe_omegaconf(err: Any) -> str:
    from omegaconf.errors import ConfigKeyError, MissingMandatoryValue

    key = err.full_key or err.key or "config"
    msg = _first_line(err.msg or err)
    if isinstance(err, MissingMandatoryValue):
        return f"{key}: required, but not set (???)"
    if isinstance(err, ConfigKeyError) or " not in '" in msg:
        where = err.object_type_str or "the config"
        return f"{key}: no such key in {where} (a typo? list the keys with --cfg job)"
    m = _CONVERT.search(msg)
    if m:
        return f"{key}: not a valid {m['to'].lower()} ({m['value']})"
    return f"{key}: {msg}"


def _describe_hydra(err: BaseException) -> str | None:
    try:
        from hydra.errors import (
            ConfigCompositionException,
            MissingConfigException,
            OverrideParseException,
        )
        from omegaconf.errors import OmegaConfBaseException
    except ImportError:  # pragma: no cover - hydra-core is a dependency
        return None
    if isinstance(err, OmegaConfBaseException):
        return _describe_omegaconf(err)
    if isinstance(err, MissingConfigException):
        missing = str(err.missing_cfg_file or "")
        group, _, option = missing.rpartition("/")
        if group and err.options:
            return f"{group}: no such option ({option}); choose one of {', '.join(err.options)}"
        return f"{missing or 'config'}: config not found ({_first_line(err)})"
    if isinstance(err, OverrideParseException):
        return f"override {err.override!r}: cannot parse it ({_first_line(err.message)})"
    if isinstance(err, ConfigCompositionException):
        if isinstance(err.__cause__, OmegaConfBaseException):
            return _describe_omegaconf(err.__cause__)
        # Hydra's ConfigCompositionException carries the failing override only in its message
        # (no attribute names the key or the value), so its three wordings are matched here; an
        # unknown wording falls through to the message on one line.
        text = str(err)
        value = re.search(r"use \+[^=\s]+=(.*)$", text, re.MULTILINE)
        shown = f" ({value[1]})" if value else ""
        m = re.match(r"Could not override '([^']+)'\. No match in the defaults list", text)
        if m:
            return f"{m[1]}: not a config group or key of this app{shown}"
        m = re.match(r"Could not override '([^']+)'", text)
        if m:
            return f"{m[1]}: no such key (a typo? list the keys with --cfg job){shown}"
        m = re.match(r"Could not append to config\. An item is already at '([^']+)'", text)
        if m:
            return f"{m[1]}: already set; override it without the leading + ({m[1]}=...)"
        return one_line(text)
    return None


def error_line(err: BaseException, *, before_task: bool = False) -> str:
    """The one line an app prints for ``err``: ``error: <file or field>: <what> (<value>)``.

    A ``SlamAnnError`` already reads so; Hydra and OmegaConf errors name the override's key, the
    bad value and, for a config group, its options; an ``OSError`` names its file (and, raised
    ``before_task``, the run folder ``out`` Hydra could not create); anything else gives its
    type, message and the innermost project frame it came from.
    """
    if isinstance(err, SlamAnnError):
        return f"error: {one_line(err)}"
    if isinstance(err, KeyboardInterrupt):
        return interrupt_line(err)
    hydra = _describe_hydra(err)
    if hydra is not None:
        return f"error: {one_line(hydra)}"
    if isinstance(err, OSError):
        name = err.filename
        what = err.strerror or one_line(err) or type(err).__name__
        if before_task:
            if name is not None and Path(name).exists() and not Path(name).is_dir():
                what = "an existing file is in the way"
            return f"error: out: cannot create the run folder: {what} ({name})"
        if name is not None:
            return f"error: {name}: {what} ({type(err).__name__})"
        return f"error: {type(err).__name__}: {one_line(what)}"
    detail = one_line(err) or "(no message)"
    return (
        f"error: {type(err).__name__}: {detail} (at {_origin(err)}; verbose=true shows the "
        "traceback)"
    )


def _exit_code(err: BaseException) -> int:
    if isinstance(err, Terminated):
        return 128 + err.signum
    return 128 + signal.SIGINT if isinstance(err, KeyboardInterrupt) else 1


# ---------------------------------------------------------------------------------------------
# Interruptions (SIGINT, SIGTERM)

#: What a rerun of an app does when the app says nothing else (``activity(rerun=...)``).
RERUN_AGAIN = "rerun the same command to run it again (nothing half-written is kept)"


class Terminated(KeyboardInterrupt):
    """A termination signal (SIGTERM) delivered to an app, raised where its main thread runs.

    A ``KeyboardInterrupt``, so that everything that cleans up after Ctrl-C (``finally`` blocks,
    ``atomic_path``, Lightning's shutdown) does so after ``kill`` too, and ``except Exception``
    never swallows it. ``signum``: the signal's number (the exit status is 128 + it)."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = int(signum)


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _raise_interrupt(signum: int, frame: Any) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt(signal.SIGINT)
    raise Terminated(signum)


@contextlib.contextmanager
def interrupt_handlers() -> Iterator[None]:
    """While the block runs, SIGINT raises ``KeyboardInterrupt`` and SIGTERM ``Terminated``;
    the previous handlers come back after it. Does nothing outside the main thread (Python lets
    only the main thread install handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in saved:
        signal.signal(s, _raise_interrupt)
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def activity(what: str | None, rerun: str | None = None) -> Iterator[None]:
    """Name what the app is doing while the block runs (``stage evaluate``; None: nothing
    named), and, with ``rerun``, what running the same command again does then; an interrupt's
    line says both.

    The names are put back when the block ends normally; after an exception they stay, so that
    the boundary, which prints the line after the block has unwound, still knows them."""
    saved = (_state.activity, _state.rerun)
    _state.activity = what
    if rerun is not None:
        _state.rerun = rerun
    yield
    _state.activity, _state.rerun = saved


def _app_name() -> str | None:
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    return name if name.startswith("slam-ann-") else None


def interrupt_line(err: KeyboardInterrupt) -> str:
    """The one line for an interrupt: which app, by which signal, during what, and what a rerun
    of the same command does (``error: slam-ann-pipeline interrupted by SIGTERM during stage
    sweep; rerun the same command to resume (finished stages are kept)``)."""
    signum = err.signum if isinstance(err, Terminated) else None
    if signum is None and err.args and isinstance(err.args[0], signal.Signals):
        signum = err.args[0]  # raised by _raise_interrupt for SIGINT
    app = _app_name()
    line = f"error: {app} interrupted" if app else "error: interrupted"
    if signum is not None:
        line += f" by {_signal_name(signum)}"
    if _state.activity:
        line += f" during {_state.activity}"
    return f"{line}; {_state.rerun or RERUN_AGAIN}"


def run_app(task: Callable[[DictConfig], T]) -> Callable[[DictConfig], T]:
    """Wrap a Hydra task so that any exception prints one ``error:`` line (``error_line``) and
    exits with status 1 (130 on Ctrl-C, 143 on SIGTERM: ``interrupt_line``); under ``verbose``
    it propagates with its traceback."""

    @functools.wraps(task)
    def wrapped(cfg: DictConfig) -> T:
        _state.started = True
        try:
            return task(cfg)
        except SystemExit:
            raise
        except BaseException as err:
            if _is_verbose():
                raise
            print(error_line(err), file=sys.stderr)
            raise SystemExit(_exit_code(err)) from None

    return wrapped


def cli_entry(entry: Callable[[], Any] | None = None, *, rerun: str | None = None) -> Any:
    """Wrap a console entry point (a ``@hydra.main`` function, or one that calls it) so that a
    failure *before* the task, inside Hydra (an override it cannot parse or compose, a run folder
    it cannot create), is one ``error:`` line too, never Hydra's multi-line report.

    ``verbose=true`` on the command line (removed before Hydra parses it) or
    ``HYDRA_FULL_ERROR=1`` prints the traceback before the line. SIGINT and SIGTERM raise
    ``KeyboardInterrupt`` / ``Terminated`` while the app runs (``interrupt_handlers``); the
    interrupt line ends with ``rerun`` (``@cli_entry(rerun=...)``; default ``RERUN_AGAIN``), what
    running the same command again does.
    """
    if entry is None:
        return functools.partial(cli_entry, rerun=rerun)

    @functools.wraps(entry)
    def main() -> None:
        from slam_ann.heap import tune_heap

        tune_heap()  # a SLAM run's heap would fragment under glibc's defaults (slam_ann.heap)
        args, verbose = take_verbose(sys.argv[1:])
        sys.argv = [sys.argv[0], *args]
        verbose = _env_verbose() if verbose is None else verbose
        saved = os.environ.get("HYDRA_FULL_ERROR")
        _state.verbose, _state.started = verbose, False
        # Hydra reports an exception itself (multi-line, and for compose errors without the key)
        # unless HYDRA_FULL_ERROR=1, when it re-raises: set it, so every exception comes here.
        os.environ["HYDRA_FULL_ERROR"] = "1"
        _state.activity, _state.rerun = None, rerun
        try:
            with interrupt_handlers():
                entry()
        except SystemExit:
            raise
        except BaseException as err:
            if verbose:
                traceback.print_exc()
            print(error_line(err, before_task=not _state.started), file=sys.stderr)
            raise SystemExit(_exit_code(err)) from None
        finally:
            if saved is None:
                os.environ.pop("HYDRA_FULL_ERROR", None)
            else:
                os.environ["HYDRA_FULL_ERROR"] = saved
            _state.verbose, _state.started = None, False
            _state.activity, _state.rerun = None, None

    return main


def report_errors(body: Callable[[], int]) -> int:
    """Run an argparse app's ``body`` behind the same boundary as ``run_app``: any exception
    prints one ``error:`` line and gives status 1 (130 on Ctrl-C, 143 on SIGTERM);
    ``HYDRA_FULL_ERROR=1`` re-raises it with its traceback. Returns the body's status."""
    try:
        with interrupt_handlers():
            return body()
    except SystemExit:
        raise
    except BaseException as err:
        if _env_verbose():
            raise
        print(error_line(err), file=sys.stderr)
        return _exit_code(err)


# ---------------------------------------------------------------------------------------------
# Checks before any work starts (output folders: slam_ann.io.atomic.check_output_folder; the
# device: slam_ann.device.resolve_device, re-exported here for the apps)


try:  # Hydra is a dependency; the callback base is only needed inside a Hydra app
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover
    _HydraCallback = object


class RunFolderCheck(_HydraCallback):
    """Hydra callback (``configs/run_dir/default.yaml``): check the run folder ``out`` before
    Hydra creates it, so an existing file or an unwritable place is one ``error: out:`` line.

    Hydra turns an exception in a callback into a warning and goes on, so a failed check prints
    its line and exits here (``SystemExit`` is not an ``Exception``: Hydra lets it through).
    """

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Check ``hydra.run.dir`` (``${out}``)."""
        self._check(config.hydra.run.dir)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Check ``hydra.sweep.dir`` (``${out}``)."""
        self._check(config.hydra.sweep.dir)

    @staticmethod
    def _check(folder: Any) -> None:
        try:
            check_output_folder(str(folder), "out")
        except SlamAnnError as err:
            if _is_verbose():
                traceback.print_exc()
            print(error_line(err), file=sys.stderr)
            raise SystemExit(1) from None


def progress(iterable=None, **kwargs):
    """A tqdm progress bar on stderr (``disable=None`` hides it when stderr is not a terminal)."""
    from tqdm.auto import tqdm

    kwargs.setdefault("dynamic_ncols", True)
    kwargs.setdefault("mininterval", 0.5)
    kwargs.setdefault("disable", None)  # no bars in log files and CI output
    return tqdm(iterable, **kwargs)
