"""The layering of docs/architecture.md, checked on the source: every import of every module (also
those inside functions and under TYPE_CHECKING) points down, and the import graph has no circle.

A new upward import (storage importing the runner, the API importing the runner loop, ...) fails
this test with the file, the line and the rule it breaks.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROJECT = ("catgait_core", "workers", "service", "db")

# layer -> the project layers it may import (besides itself). Listed top-down.
ALLOWED: dict[str, set[str]] = {
    "service.cli": {"service.main", "service.api", "service.runner", "service.storage", "service.jobs",
                    "service.settings", "service.telemetry", "workers", "catgait_core"},
    "service.main": {"service.api", "service.storage", "service.settings"},
    "service.runner": {"service.storage", "service.jobs", "service.settings", "service.telemetry", "workers",
                       "catgait_core"},
    "service.api": {"service.storage", "service.jobs", "service.settings", "service.telemetry", "catgait_core"},
    # a backfill stores what the commits store, so it may use their pure definitions and array format
    "db.migrations": {"service.storage.models", "service.storage.engine", "service.storage.arrays",
                      "service.jobs.convergence", "service.jobs.description"},
    "service.storage": {"service.jobs", "service.settings", "catgait_core"},
    "service.jobs": {"catgait_core"},
    "service.settings": set(),
    "service.telemetry": set(),
    "workers": {"catgait_core"},
    "catgait_core": set(),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _layer(module: str) -> str | None:
    """The most specific layer a module belongs to (`service.storage.models` -> `service.storage`)."""
    best = None
    for layer in ALLOWED:
        if (module == layer or module.startswith(layer + ".")) and (best is None or len(layer) > len(best)):
            best = layer
    return best


def _allowed(source_layer: str, target: str) -> bool:
    target_layer = _layer(target)
    if target_layer is None or target_layer == source_layer:
        return True
    rules = ALLOWED[source_layer]
    return any(target == r or target.startswith(r + ".") for r in rules) or target_layer in rules


def _sources() -> Iterator[Path]:
    for top in PROJECT:
        yield from sorted((REPO / top).rglob("*.py"))


def _imports(path: Path) -> Iterator[tuple[int, str]]:
    """(line, imported project module) for every import statement in the file, at any depth."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from service import telemetry` imports the module service.telemetry
            names = [f"{base}.{a.name}" if _is_module(f"{base}.{a.name}") else base for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in PROJECT:
                yield node.lineno, name


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (REPO / rel.with_suffix(".py")).is_file() or (REPO / rel / "__init__.py").is_file()


def test_every_import_points_down() -> None:
    broken = []
    for path in _sources():
        layer = _layer(_module_name(path))
        if layer is None:
            continue
        for line, target in _imports(path):
            if not _allowed(layer, target):
                broken.append(f"{path.relative_to(REPO)}:{line}: {layer} may not import {target}")
    assert not broken, "imports that run up a layer:\n" + "\n".join(broken)


# Above storage nobody sees an ORM row: the API, the runner and the CLI read typed results through
# `service.storage.reads` and write through `repository` / `generations`.
ROW_FREE = ("service.api", "service.runner", "service.cli", "service.main")


def test_no_orm_rows_above_storage() -> None:
    seen = []
    for path in _sources():
        if _layer(_module_name(path)) not in ROW_FREE:
            continue
        seen += [f"{path.relative_to(REPO)}:{line}: imports {target}" for line, target in _imports(path)
                 if target == "service.storage.models" or target.startswith("service.storage.models.")]
    assert not seen, "ORM rows used above storage (read them through service.storage.reads):\n" + "\n".join(seen)


def test_no_import_cycle_between_modules() -> None:
    """Module-level imports only (what runs at import time): no module waits on itself."""
    graph: dict[str, set[str]] = {}
    for path in _sources():
        module = _module_name(path)
        tree = ast.parse(path.read_text())
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        wanted = {n.lineno for n in top}
        graph[module] = {t for line, t in _imports(path) if line in wanted and t != module}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (cycle := visit(t)) is not None:
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)) is not None:
            pytest.fail("import cycle: " + " -> ".join(cycle))


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    """The rules themselves: storage importing the runner is refused, the job model is not."""
    assert not _allowed("service.storage", "service.runner.algorithm")
    assert not _allowed("service.api", "service.runner.runner")
    assert not _allowed("service.jobs", "service.storage.models")
    assert not _allowed("catgait_core", "service.settings")
    assert not _allowed("workers", "service.storage")
    assert _allowed("service.storage", "service.jobs.spec")
    assert _allowed("db.migrations", "service.storage.models")
    assert not _allowed("db.migrations", "service.storage.repository")
