"""Comment lines per 100 code lines of the modules whose "why" is least obvious; JSON.

    python benchmarks/comments.py                 # the modules below
    python benchmarks/comments.py slam_ann/io     # any files or folders (.py, .c)

How it counts, per file:

- a *comment line* is a line whose first non-blank characters are ``#`` (Python) or, in C,
  ``//``, ``/*`` or any line inside a ``/* ... */`` block (its `` *`` continuation lines too);
- a *code line* is any other non-blank line, docstrings included: a docstring is not a comment,
  and its lines count as code, so a long docstring lowers the ratio;
- a trailing comment after code (``x = 1  # why``) does not count as a comment line;
- ratio = 100 * comment lines / code lines.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The kernels, resampling, the map cells and pool, the lag estimator, the self-calibration pairs.
DEFAULT = (
    "slam_ann/rbpf/native/kernels.c",
    "slam_ann/rbpf/filter.py",
    "slam_ann/rbpf/resample.py",
    "slam_ann/grid/cells.py",
    "slam_ann/grid/pool.py",
    "slam_ann/sync/lag.py",
    "slam_ann/selfcal/pairs.py",
)


def count_lines(path: Path) -> tuple[int, int]:
    """``(comment lines, code lines)`` of one .py or .c file, as the module docstring says."""
    comments = code = 0
    in_block = False  # inside a C /* ... */ comment
    is_c = path.suffix in (".c", ".h")
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not line:
            continue
        if is_c:
            if in_block:
                comments += 1
                in_block = "*/" not in line
                continue
            if line.startswith("//"):
                comments += 1
                continue
            if line.startswith("/*"):
                comments += 1
                in_block = "*/" not in line[2:]
                continue
            code += 1
        elif line.startswith("#"):
            comments += 1
        else:
            code += 1
    return comments, code


def files_of(targets: list[str]) -> list[Path]:
    """Every .py and .c file named or under a named folder, relative to the repository."""
    out: list[Path] = []
    for t in targets:
        p = ROOT / t
        if p.is_dir():
            out += sorted(q for q in p.rglob("*") if q.suffix in (".py", ".c"))
        else:
            out.append(p)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("targets", nargs="*", default=list(DEFAULT))
    args = ap.parse_args(argv)
    rows = []
    for path in files_of(args.targets):
        c, n = count_lines(path)
        rows.append(
            {
                "file": str(path.relative_to(ROOT)),
                "comment_lines": c,
                "code_lines": n,
                "per_100": round(100.0 * c / n, 1) if n else None,
            }
        )
    total_c = sum(r["comment_lines"] for r in rows)
    total_n = sum(r["code_lines"] for r in rows)
    for r in rows:
        ratio = "-" if r["per_100"] is None else r["per_100"]
        print(f"{ratio:>5} {r['comment_lines']:>4} / {r['code_lines']:<5} {r['file']}",
              file=sys.stderr)  # fmt: skip
    json.dump(
        {
            "files": rows,
            "total": {
                "comment_lines": total_c,
                "code_lines": total_n,
                "per_100": round(100.0 * total_c / total_n, 1) if total_n else None,
            },
        },
        sys.stdout,
        indent=2,
    )
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
