"""The layer order of the packages (docs/architecture.md): a module imports only from its own unit or from a lower
layer, at module top or inside a function alike. A new upward import fails here; the known ones are listed with
their reason and must disappear from the list once fixed (an entry that no longer occurs fails too)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("simradar", "r4dyn")

#: Lowest first. A module belongs to the longest entry that prefixes its dotted name; a unit is that entry.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("simradar", "r4dyn", "simradar.errors", "simradar.typed", "simradar.progress", "simradar.spec"),  # roots: names
    ("simradar.geometry", "simradar.config"),
    ("simradar.sweep",),
    ("simradar.io",),  # the ground floor shared by both packages: codecs, tables, atomic writes
    ("simradar.stages", "simradar.stats", "simradar.demo"),
    ("simradar.pipeline", "simradar.sources"),
    ("simradar.runner", "simradar.synth"),
    ("simradar.convert", "simradar.merge"),
    ("simradar.cli",),
    ("simradar.__main__",),
    ("r4dyn.settings",),  # the config tree's mechanics
    ("r4dyn.geometry", "r4dyn.colormap", "r4dyn.models", "r4dyn.data.sample", "r4dyn.radar.modes"),
    ("r4dyn.losses", "r4dyn.radar", "r4dyn.eval.metrics", "r4dyn.eval.classes", "r4dyn.eval.upsample",
     "r4dyn.eval.structure"),
    ("r4dyn.eval.groundtruth", "r4dyn.eval.results", "r4dyn.eval.conditions"),
    ("r4dyn.eval.report", "r4dyn.eval.score"),
    ("r4dyn.data",),
    ("r4dyn.train",),
    ("r4dyn.predict",),
    ("r4dyn.eval", "r4dyn.onnx_export"),  # the evaluation commands: run, external, compare, the studies' checks
    ("r4dyn.viz",),
    ("r4dyn.transfer",),  # the nuScenes -> KITTI transfer study
    ("r4dyn.study",),  # the studies' orchestration (plans, stages, runs, statistics); studies/ scripts use it
    ("r4dyn.cli", "r4dyn.__main__"),
)

#: Upward imports that exist today, each (importer, imported) with why it is there; fix them, then drop the entry.
KNOWN_UPWARD: dict[tuple[str, str], str] = {}


def _module(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")}


def _unit(name: str) -> tuple[int, str]:
    best = max((e for layer in LAYERS for e in layer if name == e or name.startswith(e + ".")), key=len)
    return next(i for i, layer in enumerate(LAYERS) if best in layer), best


def _imports(path: Path, known: set[str]) -> list[tuple[str, int]]:
    """(imported module, line) of every import of a project module in ``path``, top level or nested; ``from a
    import b`` names the module ``a.b`` when that is one."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in PACKAGES:
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in known]
            out += [(s, node.lineno) for s in subs] or [(node.module, node.lineno)]
    return out


def _upward() -> dict[tuple[str, str], str]:
    mods = _modules()
    found = {}
    for name, path in mods.items():
        layer, unit = _unit(name)
        for target, line in _imports(path, set(mods)):
            t_layer, t_unit = _unit(target)
            if t_unit != unit and t_layer >= layer:
                found[(name, target)] = f"{path.relative_to(REPO)}:{line}"
    return found


def test_every_module_has_a_layer():
    for name in _modules():
        assert _unit(name)


def test_no_import_goes_up_the_layers():
    found = _upward()
    new = {k: v for k, v in found.items() if k not in KNOWN_UPWARD}
    assert not new, "upward imports (importer -> imported, where): " + "; ".join(
        f"{a} -> {b} ({w})" for (a, b), w in sorted(new.items()))
    gone = set(KNOWN_UPWARD) - set(found)
    assert not gone, f"fixed, drop from KNOWN_UPWARD: {sorted(gone)}"


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The check itself: an import of the CLI from the geometry layer is flagged (mutation of the input)."""
    fake = tmp_path / "simradar" / "geometry.py"
    fake.parent.mkdir()
    fake.write_text("def f():\n    from simradar.cli.main import main\n")
    assert _imports(fake, {"simradar.cli.main"}) == [("simradar.cli.main", 2)]
    assert _unit("simradar.geometry")[0] < _unit("simradar.cli.main")[0]
    assert _unit("r4dyn.eval.metrics")[0] < _unit("r4dyn.data.nuscenes")[0] < _unit("r4dyn.eval.run")[0]


def test_studies_import_no_file_by_path():
    """The study scripts import the installed packages (``r4dyn.study`` for the orchestration), never a file by its
    path: no ``sys.path`` edits, no ``importlib`` loading of a sibling script."""
    found = []
    for path in sorted((REPO / "studies").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Attribute):
                continue
            if node.attr in ("spec_from_file_location", "module_from_spec") or (
                    node.attr == "path" and getattr(node.value, "id", "") == "sys"):
                found.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not found, f"studies import by path: {', '.join(found)}"


#: Modules that import project modules inside functions, with why: a command's stack is imported only when that
#: command runs, so that ``--help`` and the other commands stay fast (``r4dyn --help`` 0.1 s, not 1.1 s with torch).
LAZY_IMPORTS = {
    "r4dyn/cli.py": "the r4dyn command: each subcommand imports its stack (torch) when it runs",
    "simradar/cli/": "one module per simradar command, imported to build the parser",
    "r4dyn/transfer/eval_kitti.py": "the transfer command, whose arguments r4dyn's parser also builds",
    "r4dyn/transfer/frames.py": "imported by the transfer command's parser: torch and scipy only when frames are read",
}


def test_imports_sit_at_module_top_outside_the_commands():
    found = []
    for path in _modules().values():
        rel = str(path.relative_to(REPO))
        if any(rel == k or (k.endswith("/") and rel.startswith(k)) for k in LAZY_IMPORTS):
            continue
        tree = ast.parse(path.read_text())
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom) and id(node) not in top:
                mod = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                if node.__dict__.get("level", 0) == 0 and mod and mod.split(".")[0] in PACKAGES:
                    found.append(f"{rel}:{node.lineno} ({mod})")
    assert not found, f"project imports inside functions (move them to the module top): {', '.join(found)}"
