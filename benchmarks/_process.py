"""Run a benchmark child process and measure it from outside: user + sys CPU, wall, peak RSS.

Every command runs under a small launcher process (``LAUNCHER``) that spawns it and reads its
``os.wait4`` rusage. Measured straight from the benchmark, a child's peak RSS would include the
benchmark's own: Linux carries the high-water mark of the address space a process leaves at
``exec`` into ``ru_maxrss``, and a child spawned by ``subprocess`` (vfork) leaves its parent's.
On this machine a parent holding 613 MiB made ``/bin/true`` report 613 MiB, and
``benchmarks/memory.py``, whose process builds the 100 x 100 m floor's bag (~475 MiB) before
timing ``slam-ann-slam`` on it, reported 475 MiB for a run that peaks at 431. The launcher is a
fresh interpreter (~10 MiB), so nothing above that reaches the figures.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

# argv: result file, command...; exits with the command's status (128 + signal if killed)
LAUNCHER = """
import json, os, sys, time
t0 = time.perf_counter()
pid = os.posix_spawnp(sys.argv[2], sys.argv[2:], os.environ)
_, status, ru = os.wait4(pid, 0)
wall = time.perf_counter() - t0
with open(sys.argv[1], "w") as f:
    json.dump({"user_s": ru.ru_utime, "sys_s": ru.ru_stime, "wall_s": wall,
               "peak_rss_mib": ru.ru_maxrss / 1024}, f)
code = os.waitstatus_to_exitcode(status)
sys.exit(code if code >= 0 else 128 - code)
"""


def measure_process(
    cmd: list[str], stdout, stderr, cwd: str | None = None, env: dict | None = None
) -> tuple[int, dict]:
    """Run ``cmd`` (output to the open files ``stdout`` / ``stderr``, environment ``env``,
    default this process's) under ``LAUNCHER``;
    returns its exit code and ``{"cpu_s", "user_s", "sys_s", "wall_s", "peak_rss_mib"}`` of the
    command's process alone (``os.wait4``)."""
    with tempfile.TemporaryDirectory() as tmp:
        result = os.path.join(tmp, "rusage.json")
        proc = subprocess.Popen(
            [sys.executable, "-c", LAUNCHER, result, *cmd],
            stdout=stdout,
            stderr=stderr,
            text=True,
            cwd=cwd,
            env=env,
        )
        code = proc.wait()
        if not os.path.isfile(result):  # the launcher itself failed (command not found, ...)
            return (code or 1), {}
        with open(result) as f:
            usage = json.load(f)
    usage["cpu_s"] = usage["user_s"] + usage["sys_s"]
    return code, usage


def run_measured(cmd: list[str], what: str) -> dict:
    """Run ``cmd``, parse its ``RESULT <json>`` stdout line, add ``cpu_s``, ``user_s``,
    ``sys_s``, ``process_wall_s`` and ``process_peak_rss_mib`` (``measure_process``: the child
    alone). Output goes to files, not pipes, so a chatty child cannot block on a full pipe."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        code, usage = measure_process(cmd, out, err)
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    if code != 0:
        raise RuntimeError(f"{what} failed: {stderr.strip()[-2000:]}")
    line = next(ln for ln in stdout.splitlines() if ln.startswith("RESULT "))
    res = json.loads(line[len("RESULT ") :])
    res.update(
        cpu_s=usage["cpu_s"],
        user_s=usage["user_s"],
        sys_s=usage["sys_s"],
        process_wall_s=usage["wall_s"],
        process_peak_rss_mib=usage["peak_rss_mib"],
    )
    return res
