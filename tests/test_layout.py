"""The package's layout: imports flow one way through the stages, and no module imports itself back.

The stages, lowest first (a module may import from its own stage's base modules and from
lower stages; sibling folders of one stage do not import each other):

0. base: ``errors``, ``materials``, ``progress``, ``linalg``, ``solvers``, ``registry``
1. discretisation and operators: ``cuf/`` (sections, expansions, axial elements, beams) and
   ``peridynamics/`` (zones, particles, bonds, K^PD)
2. systems: ``coupling/`` (ties, the coupled system, solver routes, multigrid) and
   ``solid`` (the 3D reference)
3. ``scene/`` (descriptions, builder, built-in scenes)
4. ``io/`` (XDMF, plots)
5. ``studies/`` (measures, rows, sweeps)
6. ``cli``, ``__main__`` and the package root (which re-exports the public API)

Every import counts: at module level, inside a function (a lazy import still makes the
modules depend on each other) and under ``if TYPE_CHECKING:`` (a type named in a signature is
a dependency of the design too).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "dolfinx_pdcuf"
ROOT = "dolfinx_pdcuf"

STAGES: dict[str, int] = {
    "errors": 0, "materials": 0, "progress": 0, "linalg": 0, "solvers": 0, "registry": 0, "native": 0,
    "cuf": 1, "peridynamics": 1,
    "coupling": 2, "solid": 2,
    "scene": 3,
    "io": 4,
    "studies": 5,
    "cli": 6, "__main__": 6, "": 6,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = [ROOT, *rel.parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The package modules that ``name`` imports (lazy and TYPE_CHECKING imports included)."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import submodule" imports the submodule
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
        for t in targets:
            if t == ROOT or t.startswith(ROOT + "."):
                while t not in modules and "." in t:
                    t = t.rsplit(".", 1)[0]
                if t in modules and t != name:
                    out.add(t)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, name, modules) for name, path in modules.items()}


def _stage_of(module: str) -> tuple[str, int]:
    top = module[len(ROOT) + 1:].split(".")[0] if module != ROOT else ""
    if top not in STAGES:
        raise AssertionError(f"module {module} is in no stage: add its folder to STAGES in {__file__}")
    return top, STAGES[top]


def test_every_module_has_a_stage():
    for m in _modules():
        _stage_of(m)


def test_no_upward_or_sideways_import():
    bad = []
    for m, deps in _graph().items():
        top, s = _stage_of(m)
        for d in deps:
            dtop, ds = _stage_of(d)
            if m == f"{ROOT}.{dtop}" or d == f"{ROOT}.{top}" and top:
                continue  # a folder's __init__ and its own modules
            if ds > s or (ds == s and dtop != top and 0 < s < 6):
                bad.append(f"{m} (stage {s}, {top or 'root'}) imports {d} (stage {ds}, {dtop})")
    assert not bad, "imports against the stage order:\n" + "\n".join(sorted(bad))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    g = _graph()
    # A folder's __init__ re-exports its modules; those modules importing the folder's
    # public names back is the one edge that is not a cycle of design, and it is not
    # allowed either: modules import from the module that defines a name.
    cycles = _cycles(g)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
])
def test_cycle_finder(graph, expected):
    assert _cycles(graph) == expected


def test_the_checks_see_the_imports():
    """The graph is not empty and holds known edges (a parser that missed every import would pass)."""
    g = _graph()
    assert f"{ROOT}.cuf.section" in g[f"{ROOT}.cuf.beam"]
    assert f"{ROOT}.errors" in g[f"{ROOT}.peridynamics.zone"]
    assert sum(len(v) for v in g.values()) > 100
