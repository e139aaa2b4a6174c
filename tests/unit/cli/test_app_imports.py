"""No module imports an app (issue 14): the console entry modules are leaves; what two apps
share lives in a library module (``slam_ann.cli.runs``, ``slam_ann.eval.comparison``, ...)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
#: Installed package name of each source folder (pyproject's package-dir).
PACKAGES = {"slam_ann": "slam_ann", "training": "slam_ann_training", "export": "slam_ann_export"}
APPS = {
    "slam_ann.cli.simulate",
    "slam_ann.cli.calibrate",
    "slam_ann.cli.correct_bag",
    "slam_ann.cli.slam",
    "slam_ann.cli.evaluate",
    "slam_ann.cli.evaluate_summary",
    "slam_ann.cli.groundtruth",
    "slam_ann_training.train",
    "slam_ann_training.sweep_summary",
    "slam_ann_training.pipeline",
    "slam_ann_export.cli",
}

#: Known, to be removed: ``summarise`` still lives in the sweep_summary app (issue 14 follow-up:
#: move it to a library module of slam_ann_training and import it from there).
KNOWN = {
    "training/callbacks.py imports slam_ann_training.sweep_summary",
    "training/pipeline.py imports slam_ann_training.sweep_summary",
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [PACKAGES[rel.parts[0]], *rel.parts[1:]]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, name: str) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return found


def test_no_module_imports_an_app():
    bad = []
    for folder in PACKAGES:
        for path in sorted((ROOT / folder).rglob("*.py")):
            name = _module_name(path)
            for target in sorted(_imports(path, name) & APPS - {name}):
                bad.append(f"{path.relative_to(ROOT)} imports {target}")
    assert set(bad) <= KNOWN, "\n".join(sorted(set(bad) - KNOWN))
