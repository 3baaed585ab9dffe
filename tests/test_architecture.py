"""The import contract: the package's import graph has no cycle, and the pure floor
(config, geometry, signals, indices, design, analysis, desirability, models, errors) and
the planning above it import nothing that starts processes, touches the store or reads
the clock, function-level imports included. docs/architecture.md holds the same graph.

Plain Python: each module's AST is walked for ``import`` statements (those under
``if TYPE_CHECKING:`` only name types and are left out).
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "orchestrator"
DOC = REPO / "docs" / "architecture.md"

#: pure: values in, values out; no files written, no processes, no store, no clock
PURE_FLOOR = ("orchestrator.config", "orchestrator.geometry", "orchestrator.signals", "orchestrator.indices",
              "orchestrator.design", "orchestrator.analysis", "orchestrator.desirability", "orchestrator.models",
              "orchestrator.errors", "orchestrator.noise", "orchestrator.intervals", "orchestrator.limits",
              "orchestrator.deckcheck", "orchestrator.slurm_settings", "orchestrator.executors.slurm_parsers",
              "orchestrator.bands", "orchestrator.verdict", "orchestrator.seedvar")
#: above the floor, these read (and casedir writes) files, but start nothing, touch no
#: store and read no clock: the planning of a campaign and the reading of a case
NO_PROCESS_STORE_OR_CLOCK = PURE_FLOOR + (
    "orchestrator.campaign", "orchestrator.render", "orchestrator.templating", "orchestrator.casedir",
    "orchestrator.evaluate")
#: what starts processes or threads, touches the store, or reads the clock
FORBIDDEN = ("subprocess", "multiprocessing", "concurrent", "threading", "signal", "sqlite3", "time",
             "datetime", "orchestrator.launch", "orchestrator.executors", "orchestrator.store",
             "orchestrator.calibrate", "orchestrator.progress", "orchestrator.report", "orchestrator.cli")
#: the pure floor writes no files either
FORBIDDEN_IN_FLOOR = FORBIDDEN + ("shutil", "tempfile", "orchestrator.casedir", "orchestrator.render")


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return skip


def imports_of(module: str, path: Path | None = None) -> set[str]:
    """Every module ``module`` (at ``path``, default its file) imports at run time
    (top-level or inside functions): package modules by their full name, others by their
    top-level name."""
    tree = ast.parse((path or MODULES[module]).read_text())
    skip = _type_checking_nodes(tree)
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(_resolve(a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "__future__":
                continue
            for a in node.names:
                # ``from orchestrator import config``: the submodule; else the module itself
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES else _resolve(node.module))
    out.discard(module)
    return out


def _resolve(name: str) -> str:
    if name.startswith("orchestrator"):
        while name not in MODULES and "." in name:
            name = name.rsplit(".", 1)[0]
        return name
    return name.split(".")[0]


def package_graph() -> dict[str, set[str]]:
    return {m: {i for i in imports_of(m) if i in MODULES} for m in MODULES}


def reach(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def _forbidden(name: str, forbidden: tuple[str, ...]) -> bool:
    return any(name == f or name.startswith(f + ".") for f in forbidden)


def test_the_package_import_graph_has_no_cycle():
    graph = package_graph()
    cycles = sorted(m for m in graph if m in reach(graph, m) and m != "orchestrator")
    assert cycles == [], f"modules on an import cycle: {cycles}"


@pytest.mark.parametrize("module", NO_PROCESS_STORE_OR_CLOCK)
def test_planning_and_case_reading_start_nothing_touch_no_store_and_read_no_clock(module):
    graph = package_graph()
    bad = {}
    for m in {module} | reach(graph, module):
        hits = sorted(i for i in imports_of(m) if _forbidden(i, FORBIDDEN))
        if hits:
            bad[m] = hits
    assert bad == {}, f"{module} reaches side effects through {bad}"


@pytest.mark.parametrize("module", PURE_FLOOR)
def test_the_pure_floor_imports_only_the_pure_floor(module):
    graph = package_graph()
    assert reach(graph, module) <= set(PURE_FLOOR), f"{module} imports {reach(graph, module) - set(PURE_FLOOR)}"
    bad = sorted(i for i in imports_of(module) if _forbidden(i, FORBIDDEN_IN_FLOOR))
    assert bad == [], f"{module} imports {bad}"


def test_the_report_sections_read_nothing_but_the_snapshot():
    """The report's sections are pure given the snapshot ``report.read_store`` reads: they
    reach only the planning modules (no store, no case directory, no process), and ``time``
    only formats the stored timestamps (``time.localtime(ts)``)."""
    graph = package_graph()
    module = "orchestrator.report_sections"
    assert reach(graph, module) <= set(NO_PROCESS_STORE_OR_CLOCK) | {"orchestrator"}, reach(graph, module)
    forbidden = tuple(f for f in FORBIDDEN if f != "time") + ("orchestrator.casedir", "shutil", "tempfile")
    assert sorted(i for i in imports_of(module) if _forbidden(i, forbidden)) == []


def test_the_contract_checker_sees_function_level_imports(tmp_path):
    """The checker itself: imports hidden in a function body are found, type-only ones not."""
    probe = tmp_path / "probe.py"
    probe.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import sqlite3\n"
                     "def f():\n    import subprocess\n    from orchestrator import store\n"
                     "    from orchestrator.executors.local import LocalExecutor\n")
    found = imports_of("probe", probe)
    assert {"subprocess", "orchestrator.store", "orchestrator.executors.local"} <= found
    assert "sqlite3" not in found
    assert _forbidden("orchestrator.executors.local", FORBIDDEN) and not _forbidden("timeit", FORBIDDEN)


def doc_graph() -> dict[str, set[str]]:
    """The module -> imports table of docs/architecture.md."""
    rows = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"^\| `(orchestrator[\w.]*)` \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`(orchestrator[\w.]*)`", m.group(2)))
    return rows


def test_docs_architecture_lists_the_import_graph():
    assert doc_graph() == package_graph(), (
        "docs/architecture.md is out of date; regenerate its table with "
        "`python tests/test_architecture.py`")


def graph_table() -> str:
    lines = ["| module | imports (package modules) |", "|---|---|"]
    for m, deps in package_graph().items():
        lines.append(f"| `{m}` | " + (", ".join(f"`{d}`" for d in sorted(deps)) or "–") + " |")
    return "\n".join(lines)


if __name__ == "__main__":  # print the table for docs/architecture.md
    sys.stdout.write(graph_table() + "\n")
