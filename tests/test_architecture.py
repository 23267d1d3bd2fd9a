"""Architecture rules that keep the layers apart: no import cycle between modules (module-level imports), the
simulator never imports torch or r4dyn, and the study and transfer scripts never start our own tools as
commands."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("simradar", "r4dyn", "transfer")


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _graph() -> dict[str, set[str]]:
    """Module -> modules of ours it imports, at module level or inside functions (a lazy import is still a
    dependency)."""
    files = [p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")]
    names = {_module_name(p) for p in files}
    graph: dict[str, set[str]] = {}
    for p in files:
        mod = _module_name(p)
        tree = ast.parse(p.read_text())
        deps: set[str] = set()
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for t in targets:
                while t and t not in names:
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    deps.add(t)
        graph[mod] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    out, state, stack = [], {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in graph.get(n, ()):
            # a package's __init__ importing its own submodules is the normal layout, not a cycle
            if n.startswith(m + ".") or m.startswith(n + "."):
                continue
            if state.get(m) == 1:
                out.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    return out


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_simulator_never_imports_torch_or_r4dyn():
    for p in (REPO / "simradar").rglob("*.py"):
        text = p.read_text()
        for bad in ("import torch", "from torch", "import r4dyn", "from r4dyn"):
            assert bad not in text, f"{p.relative_to(REPO)}: {bad}"


def test_studies_and_transfer_call_libraries_not_commands():
    for folder in ("studies", "transfer"):
        for p in (REPO / folder).rglob("*.py"):
            text = p.read_text()
            for bad in ("subprocess", "cli.main", "cli import main", "os.system"):
                assert bad not in text, f"{p.relative_to(REPO)}: {bad}"
