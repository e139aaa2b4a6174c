"""The import graph of the installed packages: apps are leaves, and nothing imports in a circle.

Every module of ``slam_ann``, ``slam_ann_training`` (``training/``) and ``slam_ann_export``
(``export/``) is parsed with ``ast`` (nothing is imported), and every ``import`` counts: at module
level, inside a function, under ``if TYPE_CHECKING`` alike.

(a) No module imports an app module. The apps are the console entries of pyproject.toml's
    ``[project.scripts]`` (read from the file, so a new ``slam-ann-*`` app is covered when it is
    added); ``slam_ann.cli.common`` is the apps' shared helper, not an app.
(b) No import cycle: the graph of "module A imports module B" (a package's ``__init__`` counts as
    the package) has no strongly connected component with more than one module.
"""

from __future__ import annotations

import ast
import importlib.util
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("slam_ann", "slam_ann_training", "slam_ann_export")
#: Apps the brief names, checked to be among the console entries (a renamed app shows here).
KNOWN_APPS = {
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


def app_modules() -> set[str]:
    """The modules of pyproject.toml's console entries (``module:function``)."""
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    return {target.split(":")[0].strip() for target in scripts.values()}


def package_files() -> dict[str, Path]:
    """``{module name: source file}`` for every module of the installed packages."""
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        spec = importlib.util.find_spec(pkg)
        assert spec is not None and spec.submodule_search_locations, f"{pkg} is not installed"
        base = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [pkg, *rel.parts]
            if any(p == "__pycache__" or not p.isidentifier() for p in parts):
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    # The absolute name of a relative import, as importlib.util.resolve_name would give it.
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join([*base, name] if name else base)


def imports_of(module: str, path: Path, known: set[str]) -> dict[str, int]:
    """``{imported module: first line}``: the modules of ``known`` that ``module`` imports."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    found: dict[str, int] = {}

    def add(name: str, line: int) -> None:
        # `import a.b.c` also imports a and a.b; the deepest known module is the dependency.
        parts = name.split(".")
        for i in range(len(parts), 0, -1):
            candidate = ".".join(parts[:i])
            if candidate in known:
                if candidate != module:
                    found.setdefault(candidate, line)
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = (
                _resolve(module, is_package, node.level, node.module)
                if node.level
                else node.module or ""
            )
            for alias in node.names:
                # `from pkg import mod` imports the submodule pkg.mod when there is one
                sub = f"{base}.{alias.name}"
                add(sub if sub in known else base, node.lineno)
    return found


def import_graph() -> tuple[dict[str, dict[str, int]], dict[str, Path]]:
    files = package_files()
    known = set(files)
    return {m: imports_of(m, p, known) for m, p in files.items()}, files


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def test_the_apps_are_the_console_entries():
    apps = app_modules()
    assert KNOWN_APPS <= apps, f"console entries lost: {sorted(KNOWN_APPS - apps)}"
    assert "slam_ann.cli.common" not in apps
    files = package_files()
    assert apps <= set(files), f"entries with no module: {sorted(apps - set(files))}"


def test_no_module_imports_an_app():
    graph, files = import_graph()
    apps = app_modules()
    bad = [
        f"{_rel(files[m])}:{line}: {m} imports the app {dep}"
        for m, deps in sorted(graph.items())
        for dep, line in sorted(deps.items(), key=lambda kv: kv[1])
        if dep in apps
    ]
    assert not bad, "apps are leaves; move what they share into a library module:\n" + "\n".join(
        bad
    )


def test_no_import_cycle():
    graph, files = import_graph()
    found = cycles(graph)
    lines = []
    for component in found:
        members = set(component)
        edges = [
            f"  {_rel(files[m])}:{line}: {m} -> {dep}"
            for m in component
            for dep, line in sorted(graph[m].items(), key=lambda kv: kv[1])
            if dep in members
        ]
        lines.append(" <-> ".join(component) + "\n" + "\n".join(edges))
    assert not found, "import cycles (function-level imports count):\n" + "\n".join(lines)


def test_the_checker_sees_cycles_and_relative_imports():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert _resolve("p.q.m", False, 1, "n") == "p.q.n"
    assert _resolve("p.q", True, 1, "n") == "p.q.n"
    assert _resolve("p.q.m", False, 2, None) == "p"
