"""Run a benchmark child process and measure it from outside: user + sys CPU, wall, peak RSS."""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time


def run_measured(cmd: list[str], what: str) -> dict:
    """Run ``cmd``, parse its ``RESULT <json>`` stdout line, add ``cpu_s``, ``user_s``,
    ``sys_s``, ``process_wall_s`` and ``process_peak_rss_mib`` (``os.wait4``'s rusage of the
    child alone). Output goes to files, not pipes, so a chatty child cannot block on a full pipe."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{what} failed: {stderr.strip()[-2000:]}")
    line = next(ln for ln in stdout.splitlines() if ln.startswith("RESULT "))
    res = json.loads(line[len("RESULT ") :])
    res.update(
        cpu_s=usage.ru_utime + usage.ru_stime,
        user_s=usage.ru_utime,
        sys_s=usage.ru_stime,
        process_wall_s=wall,
        process_peak_rss_mib=usage.ru_maxrss / 1024,
    )
    return res
