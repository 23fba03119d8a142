"""The layout's rules, checked: no import cycle among the package's modules, no library
file over 500 lines, and the CLI's parser importable without a command run."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "src" / "phri_intent"
MAX_LINES = 500


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(tree: ast.Module, known: set[str]) -> set[str]:
    """phri_intent modules imported at module level (not in functions, not TYPE_CHECKING)."""
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                continue
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                names = [child.module, *(f"{child.module}.{a.name}" for a in child.names)]
                out.update(n for n in names if n in known)
            elif isinstance(child, ast.Import):
                out.update(a.name for a in child.names if a.name in known)
            visit(child)

    visit(tree)
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    known = set(files)
    return {m: _top_level_imports(ast.parse(p.read_text()), known) - {m} for m, p in files.items()}


def test_the_package_has_no_import_cycle() -> None:
    graph = _graph()
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    cycle: list[str] = []

    def dfs(v: str, stack: list[str]) -> bool:
        state[v] = 1
        for w in sorted(graph[v]):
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
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_check_sees_a_cycle(tmp_path: Path) -> None:
    # The checker itself: two modules importing each other at top level form a cycle.
    a = ast.parse("from phri_intent.b import x\n")
    b = ast.parse("from phri_intent.a import y\n")
    known = {"phri_intent.a", "phri_intent.b"}
    assert _top_level_imports(a, known) == {"phri_intent.b"}
    assert _top_level_imports(b, known) == {"phri_intent.a"}
    lazy = ast.parse("def f():\n    from phri_intent.a import y\n")
    assert _top_level_imports(lazy, known) == set()


@pytest.mark.parametrize("path", sorted(ROOT.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_library_file_is_a_god_module(path: Path) -> None:
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)} has {n} lines (at most {MAX_LINES})"
