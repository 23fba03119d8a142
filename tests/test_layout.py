"""The layout's rules, checked: every import follows the layer table of
``docs/architecture.md``, no import cycle among the package's module-level imports, no
library file over 500 lines."""

from __future__ import annotations

import ast
import re
from collections.abc import Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "phri_intent"
ARCHITECTURE = ROOT.parents[1] / "docs" / "architecture.md"
MAX_LINES = 500
PACKAGE = "phri_intent"
LAYERS_BEGIN, LAYERS_END = "<!-- layers:begin -->", "<!-- layers:end -->"


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(tree: ast.Module, known: set[str], *, everywhere: bool = False) -> set[str]:
    """phri_intent modules imported at module level (not in functions, not TYPE_CHECKING).

    With ``everywhere``, also those imported in functions, classes and under TYPE_CHECKING
    (the layer check: a lazy import is a dependency too; the cycle check reads module level
    only, where an import runs when the module loads). A relative import comes back as
    ``"."`` (the layer check refuses it: it reads absolute imports only).
    """
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            lazy = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) or (
                isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test)
            )
            if lazy and not everywhere:
                continue
            if isinstance(child, ast.ImportFrom) and child.level > 0:
                out.add(".")
            elif isinstance(child, ast.ImportFrom) and child.module:
                names = [child.module, *(f"{child.module}.{a.name}" for a in child.names)]
                out.update(n for n in names if n in known)
            elif isinstance(child, ast.Import):
                out.update(a.name for a in child.names if a.name in known)
            visit(child)

    visit(tree)
    return out


def _graph(*, everywhere: bool = False) -> dict[str, set[str]]:
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    known = set(files)
    return {
        m: _top_level_imports(ast.parse(p.read_text()), known, everywhere=everywhere) - {m}
        for m, p in files.items()
    }


# -- the layer table -------------------------------------------------------------------------


def layer_table(text: str) -> dict[str, tuple[int, frozenset[str]]]:
    """The layer table of ``docs/architecture.md``: row -> (layer, what it may import).

    The table sits between ``<!-- layers:begin -->`` and ``<!-- layers:end -->``; each row is
    ``| layer | `row` | may import | why |``. A row is a package or module under
    ``phri_intent`` (``data``, ``experiment.paper``; ``phri_intent`` is the package's own
    ``__init__``). "May import" lists rows or finer modules in backticks (``predict.intention``)
    and whole layers (``layer 0``, ``layers 0-3``); ``-`` is nothing.
    """
    if LAYERS_BEGIN not in text or LAYERS_END not in text:
        raise ValueError(f"no layer table: {LAYERS_BEGIN} ... {LAYERS_END} not found")
    body = text.split(LAYERS_BEGIN, 1)[1].split(LAYERS_END, 1)[0]
    rows: dict[str, tuple[int, str]] = {}
    for line in body.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or not cells[0].isdigit():
            continue
        names = re.findall(r"`([\w.]+)`", cells[1])
        if len(names) != 1:
            raise ValueError(f"layer table: row {line!r} must name one package in backticks")
        if names[0] in rows:
            raise ValueError(f"layer table: {names[0]!r} has two rows")
        rows[names[0]] = (int(cells[0]), cells[2])
    out: dict[str, tuple[int, frozenset[str]]] = {}
    for name, (layer, cell) in rows.items():
        allowed = set(re.findall(r"`([\w.]+)`", cell))
        for lo, hi in re.findall(r"layers? (\d)(?:-(\d))?", cell):
            span = range(int(lo), int(hi or lo) + 1)
            allowed |= {r for r, (n, _) in rows.items() if n in span}
        out[name] = (layer, frozenset(allowed))
    return out


def _row_of(module: str, table: Mapping[str, object]) -> str | None:
    """The most specific row of ``table`` that holds ``module`` (None: no row)."""
    if module == PACKAGE:
        return PACKAGE if PACKAGE in table else None
    best = None
    for row in table:
        full = f"{PACKAGE}.{row}"
        if row != PACKAGE and (module == full or module.startswith(full + ".")):
            if best is None or len(row) > len(best):
                best = row
    return best


def _allows(entries: frozenset[str], target: str) -> bool:
    for e in entries:
        full = PACKAGE if e == PACKAGE else f"{PACKAGE}.{e}"
        if target == full or (e != PACKAGE and target.startswith(full + ".")):
            return True
    return False


def layer_violations(
    graph: Mapping[str, set[str]], table: Mapping[str, tuple[int, frozenset[str]]]
) -> list[str]:
    """Every import of ``graph`` the layer table does not allow, as readable lines.

    A module may import its own row's modules and what its row lists; a module no row
    holds, and a relative import, are violations too.
    """
    out = []
    for module in sorted(graph):
        row = _row_of(module, table)
        if row is None:
            out.append(f"{module}: no row of the layer table holds it")
            continue
        for target in sorted(graph[module]):
            if target == ".":
                out.append(f"{module}: relative import (write it absolute)")
            elif _row_of(target, table) != row and not _allows(table[row][1], target):
                out.append(f"{module} -> {target}: `{row}` may not import it")
    return out


def test_every_import_follows_the_layer_table() -> None:
    table = layer_table(ARCHITECTURE.read_text(encoding="utf-8"))
    bad = layer_violations(_graph(everywhere=True), table)
    assert not bad, "imports against docs/architecture.md's layer table:\n" + "\n".join(bad)


def test_the_layer_table_only_looks_down() -> None:
    # A row may list only rows of its own layer or below (a finer module counts as its row).
    table = layer_table(ARCHITECTURE.read_text(encoding="utf-8"))
    for row, (layer, allowed) in table.items():
        for entry in allowed:
            home = _row_of(PACKAGE if entry == PACKAGE else f"{PACKAGE}.{entry}", table)
            assert home is not None, f"`{row}` lists `{entry}`, which no row holds"
            assert table[home][0] <= layer, f"`{row}` (layer {layer}) lists `{entry}` above it"


def test_the_layer_check_sees_a_violation() -> None:
    text = f"""{LAYERS_BEGIN}
| layer | package | may import | why |
|---|---|---|---|
| 0 | `phri_intent` | - | |
| 0 | `data` | `phri_intent` | |
| 1 | `predict` | layer 0 | |
| 2 | `control` | `phri_intent`, `predict.intention` | |
| 3 | `report` | `data` | |
| 3 | `report.pages` | layers 0-1 | |
{LAYERS_END}"""
    table = layer_table(text)
    assert table["predict"] == (1, frozenset({"phri_intent", "data"}))
    assert table["report.pages"][1] == frozenset({"phri_intent", "data", "predict"})
    graph = {
        "phri_intent": set(),
        "phri_intent.data.io": {"phri_intent"},
        "phri_intent.predict.window": {"phri_intent.data.io", "phri_intent.predict.base"},
        "phri_intent.control.arbitration": {"phri_intent.predict.intention"},
        "phri_intent.control.cgt": {"phri_intent.predict.window"},  # finer entry: not this one
        "phri_intent.data.layout": {"phri_intent.predict.window"},  # upward
        "phri_intent.report.tables": {"phri_intent.predict.base"},  # the row allows data only
        "phri_intent.report.pages.cv": {"phri_intent.predict.base", "phri_intent.report.tables"},
        "phri_intent.tuning.study": set(),  # no row
        "phri_intent.predict.base": {"."},
    }
    bad = layer_violations(graph, table)
    assert bad == [
        "phri_intent.control.cgt -> phri_intent.predict.window: `control` may not import it",
        "phri_intent.data.layout -> phri_intent.predict.window: `data` may not import it",
        "phri_intent.predict.base: relative import (write it absolute)",
        "phri_intent.report.pages.cv -> phri_intent.report.tables: "
        "`report.pages` may not import it",
        "phri_intent.report.tables -> phri_intent.predict.base: `report` may not import it",
        "phri_intent.tuning.study: no row of the layer table holds it",
    ]
    with pytest.raises(ValueError, match="two rows"):
        layer_table(text.replace("`report.pages`", "`report`"))
    with pytest.raises(ValueError, match="no layer table"):
        layer_table("# Architecture\n")


def test_the_import_reader_tells_module_level_from_lazy_imports() -> None:
    known = {"phri_intent.a", "phri_intent.b"}
    assert _top_level_imports(ast.parse("from phri_intent.b import x\n"), known) == {
        "phri_intent.b"
    }
    assert _top_level_imports(ast.parse("import phri_intent.a\n"), known) == {"phri_intent.a"}
    assert _top_level_imports(ast.parse("from phri_intent import a\n"), known) == {"phri_intent.a"}
    lazy = "def f():\n    from phri_intent.a import y\n"
    typing_only = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import phri_intent.a\n"
    assert _top_level_imports(ast.parse(lazy), known) == set()
    assert _top_level_imports(ast.parse(typing_only), known) == set()
    assert _top_level_imports(ast.parse(lazy), known, everywhere=True) == {"phri_intent.a"}
    assert _top_level_imports(ast.parse(typing_only), known, everywhere=True) == {"phri_intent.a"}
    assert _top_level_imports(ast.parse("from .b import x\n"), known) == {"."}


def _unknown_imports(tree: ast.Module, known: set[str]) -> list[str]:
    """``phri_intent`` modules imported anywhere in ``tree`` that ``known`` does not hold."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] if node.module.split(".")[0] == PACKAGE else []
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.split(".")[0] == PACKAGE]
        else:
            continue
        out += [f"line {node.lineno}: {n}" for n in names if n not in known]
    return out


@pytest.mark.parametrize(
    "path",
    sorted(p for d in ("src", "tests", "bench") for p in (ROOT.parents[1] / d).rglob("*.py")),
    ids=lambda p: str(p.relative_to(ROOT.parents[1])),
)
def test_every_import_names_a_module_of_the_package(path: Path) -> None:
    # An old path (a module that moved) fails here by name, not at run time in one test.
    known = {_module(p) for p in ROOT.rglob("*.py")}
    bad = _unknown_imports(ast.parse(path.read_text(encoding="utf-8")), known)
    assert not bad, f"{path.name} imports modules that do not exist: {bad}"


def test_the_unknown_import_check_sees_an_old_path() -> None:
    tree = ast.parse(
        "import os\nfrom phri_intent.a import x\ndef f():\n    from phri_intent.gone import y\n"
    )
    assert _unknown_imports(tree, {"phri_intent.a"}) == ["line 4: phri_intent.gone"]


# -- cycles and sizes ------------------------------------------------------------------------


def _find_cycle(graph: Mapping[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    cycle: list[str] = []

    def dfs(v: str, stack: list[str]) -> bool:
        state[v] = 1
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                cycle.extend([*stack[stack.index(w) :], w] if w in stack else [v, w])
                return True
            if w not in state and dfs(w, [*stack, w]):
                return True
        state[v] = 2
        return False

    for v in sorted(graph):
        if v not in state and dfs(v, [v]):
            break
    return cycle


def test_the_package_has_no_import_cycle() -> None:
    cycle = _find_cycle(_graph())
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_check_sees_a_cycle() -> None:
    # Two modules importing each other at top level form a cycle; a chain does not.
    a = ast.parse("from phri_intent.b import x\n")
    b = ast.parse("from phri_intent.a import y\n")
    known = {"phri_intent.a", "phri_intent.b"}
    graph = {"phri_intent.a": _top_level_imports(a, known)}
    graph["phri_intent.b"] = _top_level_imports(b, known)
    assert _find_cycle(graph) == ["phri_intent.a", "phri_intent.b", "phri_intent.a"]
    assert _find_cycle({"phri_intent.a": {"phri_intent.b"}, "phri_intent.b": set()}) == []


@pytest.mark.parametrize("path", sorted(ROOT.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_library_file_is_a_god_module(path: Path) -> None:
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)} has {n} lines (at most {MAX_LINES})"


BENCH = ROOT.parents[1] / "bench"


@pytest.mark.parametrize(
    "path",
    sorted(p for p in BENCH.glob("*.py") if '"--json"' in p.read_text()),
    ids=lambda p: p.name,
)
def test_every_bench_record_is_written_with_its_provenance(path: Path) -> None:
    # A driver that writes a record writes it through records.write_record (commit, date,
    # machine, command, versions), never as bare JSON.
    text = path.read_text(encoding="utf-8")
    assert "write_record(" in text, f"bench/{path.name} takes --json but never calls write_record"
    bare = re.findall(r"json\.dump\(|write_text\(json\.dumps", text)
    assert not bare, f"bench/{path.name} writes JSON without write_record: {bare}"
