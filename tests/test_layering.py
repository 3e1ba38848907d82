"""The layers of the library, held by its import graph.

Every import of a subsoil module counts, at module level AND inside a function (a function-local import
is still a dependency: it only hides it from whoever reads the top of the file), parsed with ``ast``
from the source, so no module is imported to check it. Only imports under ``if TYPE_CHECKING:`` do not
count: they are never run (an annotation naming a class of a layer above).

The nodes are the top-level pieces of the package (``plant``, ``machine``, ``hardware``, ...). The
allowed order, from the bottom up (:data:`LAYERS`); a piece imports only from layers below its own:

1. ``errors``
2. ``config``, ``csvtable``, ``lti``, ``figure_file`` (the one figure writer), ``threads``
3. ``plant`` (the soil's draught physics included), ``runlog``
4. ``sensors``
5. ``machine`` (gathers the plant's and the sensors' parameters)
6. ``estimation``
7. ``controllers`` (the safety supervisor included: it judges frames through its own protocol)
8. ``sim``
9. ``compaction``
10. ``hardware``, ``design``, ``ident``
11. ``isoxml``, ``report``
12. ``prescription``, ``display``
13. ``commands``
14. ``cli``

So the library never imports the command line, and no two pieces import each other by any path.
"""

import ast
from collections import defaultdict
from pathlib import Path

import pytest

import subsoil

ROOT = Path(subsoil.__file__).parent

LAYERS = (
    ("errors",),
    ("config", "csvtable", "lti", "figure_file", "threads"),
    ("plant", "runlog"),
    ("sensors",),
    ("machine",),
    ("estimation",),
    ("controllers",),
    ("sim",),
    ("compaction",),
    ("hardware", "design", "ident"),
    ("isoxml", "report"),
    ("prescription", "display"),
    ("commands",),
    ("cli",),
)
LEVEL = {piece: level for level, pieces in enumerate(LAYERS) for piece in pieces}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Every Import/ImportFrom node of ``tree``, at any depth, except those under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _imports_with_lines(path: Path, rel: Path) -> list[tuple[str, int]]:
    """``(absolute subsoil module name, line)`` of each import in ``path`` (module ``rel`` of the package),
    relative imports resolved; ``from X import y`` also counts ``X.y`` (y may be a module)."""
    package = ["subsoil", *rel.with_suffix("").parts[:-1]]
    out = []
    for node in _import_nodes(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            name = ".".join(base + ([node.module] if node.module else []))
            out.append((name, node.lineno))
            out.extend((f"{name}.{a.name}", node.lineno) for a in node.names)
        else:
            out.extend((a.name, node.lineno) for a in node.names)
    return [(n, line) for n, line in out if n == "subsoil" or n.startswith("subsoil.")]


def _imports(path: Path, rel: Path) -> set[str]:
    return {n for n, _ in _imports_with_lines(path, rel)}


def _piece(name: str) -> str | None:
    """Top-level piece of the absolute module name ``name`` (None for the package itself)."""
    parts = name.split(".")
    return parts[1].removesuffix(".py") if len(parts) > 1 else None


def _modules(root: Path = ROOT):
    for path in sorted(root.rglob("*.py")):
        yield path.relative_to(root), path


def _graph(root: Path = ROOT) -> dict[tuple[str, str], list[str]]:
    """``(piece, piece it imports) -> ['file:line', ...]`` between different top-level pieces."""
    pieces = {p.name.removesuffix(".py") for p in root.iterdir() if p.suffix == ".py" or (p / "__init__.py").exists()}
    edges = defaultdict(set)
    for rel, path in _modules(root):
        src = rel.with_suffix("").parts[0]
        for name, line in _imports_with_lines(path, rel):
            dst = _piece(name)
            if dst in pieces and dst != src and src != "__init__":
                edges[(src, dst)].add(f"{rel}:{line}")
    return {edge: sorted(where) for edge, where in edges.items()}


def _cycles(edges) -> list[list[str]]:
    """The strongly connected groups of more than one piece (Tarjan), each sorted."""
    succ = defaultdict(set)
    for a, b in edges:
        succ[a].add(b)
    index, low, stack, on, groups = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(succ[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(succ):
        if v not in index:
            visit(v)
    return groups


@pytest.fixture(scope="module")
def graph():
    return _graph()


def test_no_two_pieces_of_the_library_import_each_other_by_any_path(graph):
    edges = graph
    groups = _cycles(edges)
    where = {f"{a} -> {b}": w[:3] for (a, b), w in edges.items() if any(a in g and b in g for g in groups)}
    assert groups == [], f"import cycles {groups} through {where}"


def test_every_piece_has_a_layer_and_imports_only_from_layers_below(graph):
    edges = graph
    pieces = {a for a, _ in edges} | {b for _, b in edges}
    assert sorted(pieces - set(LEVEL)) == [], "a new top-level piece: give it its place in LAYERS"
    upward = {f"{a} -> {b}": w for (a, b), w in edges.items() if LEVEL[a] <= LEVEL[b]}
    assert upward == {}


def test_the_library_never_imports_the_command_line(graph):
    assert {edge: where for edge, where in graph.items() if edge[1] in ("commands", "cli") and edge[0] != "cli"} == {}


def test_the_check_sees_a_function_local_import(tmp_path):
    # the rule must catch the import hidden inside a function, which is how it was broken before
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from ..commands.model import run\n")
    assert "subsoil.commands.model" in _imports(probe, Path("report/probe.py"))


@pytest.fixture
def toy(tmp_path):
    """A package of three pieces: ``low`` (a module), ``mid`` and ``top`` (packages)."""
    root = tmp_path / "subsoil"
    for d in ("mid", "top"):
        (root / d).mkdir(parents=True)
        (root / d / "__init__.py").write_text("")
    (root / "__init__.py").write_text("")
    (root / "low.py").write_text("")
    (root / "mid" / "a.py").write_text("from ..low import x\n")
    (root / "top" / "b.py").write_text("from ..mid.a import y\nimport subsoil.low\n")
    return root


def test_the_graph_finds_a_cycle_closed_by_a_function_local_import(toy):
    assert _cycles(_graph(toy)) == []
    (toy / "low.py").write_text("def f():\n    from .top import b  # noqa: PLC0415\n")
    assert _cycles(_graph(toy)) == [["low", "mid", "top"]]
    assert _graph(toy)[("low", "top")] == ["low.py:2"]


def test_an_import_for_annotations_only_is_no_edge(toy):
    (toy / "low.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .top.b import B\n"
                                "else:\n    from .mid import a\n")
    edges = _graph(toy)
    assert ("low", "top") not in edges and edges[("low", "mid")] == ["low.py:5"]
