"""No import cycle among the project's modules.

Every module of the packages is parsed (not imported), and each ``import`` /
``from ... import`` statement is resolved to a project module: at module level
and inside functions alike, since an import moved into a function is how a cycle
gets hidden. ``from pkg import name`` is an edge to ``pkg.name`` when that is a
module, else to ``pkg``. Imports under ``if TYPE_CHECKING:`` are left out (they
never run). Importing ``a.b.c`` also runs the package ``__init__`` files above it;
those implicit edges are left out, as import linters do: a package's ``__init__``
is the place for a factory over its submodules (``sitemap.io.open_survey``).
"""

from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sitemap", "planning", "pipelines", "bench")


def _modules(root: Path) -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit_one(sub)
                continue
            visit_one(child)

    def visit_one(node: ast.AST) -> None:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        visit(node)

    visit(tree)
    return found


@lru_cache(maxsize=2)
def import_graph(root: Path = ROOT) -> nx.DiGraph:
    mods = _modules(root)
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]  # the package a relative import starts from
        for node in _imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                # the longest prefix that is a project module (``import a.b.c`` of a module a.b.c)
                parts = t.split(".")
                while parts and ".".join(parts) not in mods:
                    parts.pop()
                if parts and ".".join(parts) != name:
                    g.add_edge(name, ".".join(parts))
    return g


def test_graph_resolves_imports() -> None:
    """The walker sees known edges (else an empty graph would pass the cycle test)."""
    g = import_graph()
    assert g.has_edge("sitemap.io.survey_dir", "sitemap.io.survey")
    assert g.has_edge("sitemap.io", "sitemap.io.rosbag")  # a function-level import
    assert g.has_edge("pipelines.rasterize", "sitemap.raster.rasterize")
    assert g.number_of_edges() > 100


@pytest.mark.parametrize(
    "package",
    [
        "sitemap",
        "planning",
        "pipelines",
        "bench",
    ],
)
def test_no_import_cycle(package: str) -> None:
    g = import_graph()
    cycles = [c for c in nx.simple_cycles(g) if any(m == package or m.startswith(package + ".") for m in c)]
    assert not cycles, f"import cycle(s) through {package}: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])
