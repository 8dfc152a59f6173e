"""The package's layering, checked on its import statements (docs/ARCHITECTURE.md).

- a pipeline stage never imports a later stage (not even inside a function);
- the numeric kernels import no stage; rerun is imported only under ``topomap/viz``;
- no module imports another module's private (underscore) name;
- no import cycle among the modules' top-level imports.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

import topomap

ROOT = Path(topomap.__file__).resolve().parent

# the mapping pipeline in order; a module may import only stages before it
STAGES = [
    "topomap.features",
    "topomap.vocabulary",
    "topomap.similarity",
    "topomap.communities",
    "topomap.temporal",
    "topomap.merge",
    "topomap.region_vocabularies",
    "topomap.mapping",
    "topomap.localize",
    "topomap.sessions",
]


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(path: Path, *, top_level_only: bool) -> list[tuple[str, list[str]]]:
    """(module imported, names taken from it) for every import of ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    if top_level_only:  # imports under `if TYPE_CHECKING:` do not run
        nodes = [n for n in nodes if isinstance(n, (ast.Import, ast.ImportFrom))]
    out: list[tuple[str, list[str]]] = []
    package = _module_name(path)
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                if path.name != "__init__.py":
                    anchor = anchor[:-1]
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [a.name for a in node.names]
            # `from pkg import submodule` imports the submodule
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in MODULES]
            out += [(s, []) for s in subs]
            out.append((base, [n for n in names if f"{base}.{n}" not in MODULES]))
    return out


def _stage_of(module: str) -> int | None:
    for i, stage in enumerate(STAGES):
        if module == stage or module.startswith(stage + "."):
            return i
    return None


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_stage_imports_a_later_stage(module):
    own = _stage_of(module)
    if own is None:
        return
    later = [
        m
        for m, _ in _imports(MODULES[module], top_level_only=False)
        if (s := _stage_of(m)) is not None and s > own
    ]
    assert not later, f"{module} imports later stages {later}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("topomap.kernels")))
def test_kernels_import_no_stage(module):
    taken = [m for m, _ in _imports(MODULES[module], top_level_only=False)]
    stages = [m for m in taken if _stage_of(m) is not None]
    assert not stages, f"{module} imports {stages}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_rerun_only_in_viz(module):
    if module.startswith("topomap.viz"):
        return
    taken = [m for m, _ in _imports(MODULES[module], top_level_only=False)]
    assert not [m for m in taken if m == "rerun" or m.startswith("rerun.")], module


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_of_other_modules(module):
    bad = [
        f"{m}.{n}"
        for m, names in _imports(MODULES[module], top_level_only=False)
        if m.startswith("topomap") and m != module
        for n in names
        if n.startswith("_") and not n.startswith("__")
    ]
    assert not bad, f"{module} uses private names {bad}"


def test_no_import_cycles():
    graph = nx.DiGraph()
    for module, path in MODULES.items():
        graph.add_node(module)
        for m, _ in _imports(path, top_level_only=True):
            if m in MODULES and m != module:
                # a package's __init__ importing its own submodules is no cycle
                if not (path.name == "__init__.py" and m.startswith(module + ".")):
                    graph.add_edge(module, m)
    cycles = list(nx.simple_cycles(graph))
    assert not cycles, f"import cycles: {cycles[:5]}"


def test_the_check_sees_the_package():
    assert "topomap.localize.voting" in MODULES and "topomap.kernels.nn" in MODULES
    took = dict(_imports(MODULES["topomap.localize.voting"], top_level_only=True))
    assert "topomap.kernels.index" in took and "ExactIndex" in took["topomap.kernels.index"]
