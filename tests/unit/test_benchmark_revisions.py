"""A benchmark's revision build (``benchmarks/accuracy.py --against``, ``cpu_compare.py --build
LABEL=<revision>``) must run that revision's code, not the installed checkout's, also when its
work folder is given as a relative path."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs the repository's git checkout")
def test_a_revision_build_imports_the_revisions_package(tmp_path, monkeypatch):
    from accuracy import REVISION_MAIN, parse_against, slam_command

    monkeypatch.chdir(tmp_path)
    build = parse_against("HEAD", Path("work"))  # relative, as a user types it
    try:
        cmd, env = slam_command(build)
        # The build's own interpreter line, asked where it imports slam_ann from, run from the
        # checkout (whose package is first on the path of a plain ``python -c`` there).
        probe = cmd[-1].replace(REVISION_MAIN, "import slam_ann; print(slam_ann.__file__)")
        assert probe != cmd[-1]
        out = subprocess.run(
            [*cmd[:-1], probe],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        tree = (tmp_path / "work" / f"rev-{build.revision[:10]}").resolve()
        assert Path(out).resolve().is_relative_to(tree), out
    finally:
        tree = tmp_path / "work" / f"rev-{build.revision[:10]}"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
            capture_output=True,
        )
