"""``slam-ann-sweep-summary <sweep dir>``: a width sweep as a table, a plot and ``best.ckpt``.

Reads every run's ``metrics.json`` under the folder (and lists runs that left ``failed.json``, or
a ``.hydra`` folder and nothing else: interrupted), then writes into the sweep folder:

- ``summary.csv`` / ``summary.md`` / ``summary.json``: one row per run (hidden, optimiser, seed,
  raw and corrected MSE on the test split and the held-out distances, epochs, stop reason, time);
- ``mse_vs_hidden.png``: corrected MSE vs hidden width (test and held-out) beside the raw MSE
  and the noise floor when known;
- ``best.ckpt`` (a copy, safer than a link) and ``best.json``: the run with the smallest test
  corrected MSE, as the paper picks its width (``--select heldout`` picks by held-out error).

When the test pick and the held-out pick differ, the summary says so: a wide net that memorises
the 0.1 m calibration grid wins on the test split and loses between the grid points.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from slam_ann.cli.common import report_errors
from slam_ann_training.sweep import COLUMNS, SELECT, collect, summarise

__all__ = ["COLUMNS", "SELECT", "collect", "main", "summarise"]


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``slam-ann-sweep-summary``."""
    p = argparse.ArgumentParser(prog="slam-ann-sweep-summary", description=__doc__.split("\n")[0])
    p.add_argument("folder", help="sweep folder (the multirun's out=)")
    p.add_argument(
        "--select",
        choices=sorted(SELECT),
        default="test",
        help="error that picks best.ckpt (default: test, as the paper)",
    )
    args = p.parse_args(argv)

    def body() -> int:
        summary = summarise(args.folder, args.select)
        print(summary["message"])
        ckpt = ", best.ckpt" if summary["best"]["checkpoint"] else ""
        print(f"wrote {Path(args.folder) / 'summary.csv'}, mse_vs_hidden.png, best.json{ckpt}")
        return 0

    return report_errors(body)


if __name__ == "__main__":
    raise SystemExit(main())
