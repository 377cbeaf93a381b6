"""The packages' import graph, read from the source (ast, nothing is imported): the library
never imports its command line or ROS, and no module imports itself round a cycle.

``tdct_model`` and ``hw_drivers`` are ROS-free libraries (docs/architecture.md): no module
there imports ``rclpy`` or ``tdct_model.cli`` (a library that reaches into its CLI, even
lazily through a module ``__getattr__``, ties the two into one cycle). Every import counts,
also one inside a function, except under ``if TYPE_CHECKING:``; an import of a submodule
does not count the parent package's ``__init__`` it runs first.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tdct_model", "hw_drivers", "tdct_ros")
LIBRARIES = ("tdct_model", "hw_drivers")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if "launch" in path.parts or path.name == "setup.py":
                continue
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(name: str, path: Path) -> set[str]:
    """Absolute names of the modules ``name`` imports (those of this repo resolved to the
    module or package file that exists)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    anchor = base[: len(base) - (child.level - 1)]
                    mod = ".".join([*anchor, *([child.module] if child.module else [])])
                else:
                    mod = child.module or ""
                for a in child.names:  # ``from pkg import submodule`` imports the submodule
                    sub = f"{mod}.{a.name}"
                    found.add(sub if sub in MODULES else mod)
            visit(child)

    visit(tree)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _within(target: str, prefix: str) -> bool:
    return target == prefix or target.startswith(prefix + ".")


@pytest.mark.parametrize("library", LIBRARIES)
def test_the_libraries_import_neither_their_cli_nor_ros(library):
    # (tdct_model.__main__ is ``python -m tdct_model``: the command line itself)
    bad = sorted(
        f"{mod} imports {target}"
        for mod, targets in GRAPH.items() if _within(mod, library)
        for target in targets
        if not _within(mod, "tdct_model.cli") and mod != "tdct_model.__main__" and (
            _within(target, "tdct_model.cli") or _within(target, "rclpy")))
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    # edges between this repo's modules only; a package's __init__ importing its own
    # submodules is the package's layout, not a cycle (the submodule's implicit import of
    # its parent is not counted)
    edges = {m: {t for t in ts if t in MODULES and t != m} for m, ts in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def strongconnect(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_graph_sees_the_imports():
    # the reader itself: a relative, a package-level and a function-local import resolve
    assert "tdct_model.calibration_cases" in GRAPH["tdct_model.calibration"]
    assert "tdct_model.cli.parsing" in GRAPH["tdct_model.cli.calibrate"]
    assert "hw_drivers.fbgs_codec" in GRAPH["hw_drivers.fbgs"]
    assert "rclpy" in GRAPH["tdct_ros.node_support"]
