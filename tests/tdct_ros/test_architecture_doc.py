"""docs/architecture.md's node table against the code, read statically (fast, no ROS).

The table "Nodes, topics, services" must list exactly the nodes the launch file starts
(``NODES`` of ``tdct_ros/launch/tdct.launch.py``) and the experiment runner, and for each node
exactly the topics its code creates publishers and subscriptions for: the string (or
module-level constant, or f-string: ``force/tendon_<i>``) given to ``create_publisher`` /
``create_subscription`` / a thread-served ``subscribe``, in the node's module and the tdct_ros
modules it imports. ``/diagnostics`` (every node publishes it) and ``halt`` (every actuating
node subscribes to it, its own section) are not required per row; a parenthesis in a cell is a
comment, not a topic.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "architecture.md"
PKG = ROOT / "tdct_ros"
COMMON = {"/diagnostics", "halt"}


def _strip_parentheses(text: str) -> str:
    out, depth = [], 0
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth = max(depth - 1, 0)
        elif depth == 0:
            out.append(ch)
    return "".join(out)


def _norm(topic: str) -> str:
    """A topic with its placeholder segment (``tendon_<i>``, ``<i>``) as ``*``."""
    return "/".join("*" if "<" in seg else seg for seg in topic.split("/"))


def _doc_table() -> dict[str, dict]:
    lines = DOC.read_text(encoding="utf-8").splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| node (executable) |"))
    rows = {}
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        cells = [c.strip() for c in ln.strip().strip("|").split(" | ")]
        assert len(cells) == 4, f"architecture.md: a node row needs 4 cells: {ln}"
        names = re.findall(r"`([^`]+)`", cells[0])
        node, exe = names[0], (names[1] if len(names) > 1 else f"{names[0]}_node")
        if not (PKG / f"{exe}.py").is_file():
            exe = node
        rows[node] = {
            "exe": exe,
            "pub": {_norm(t) for t in re.findall(r"`([^`]+)`", _strip_parentheses(cells[1]))},
            "sub": {_norm(t) for t in re.findall(r"`([^`]+)`", _strip_parentheses(cells[2]))},
            "sub_all": cells[2].startswith("every topic"),
        }
    return rows


def _launch_nodes() -> dict[str, str]:
    """node name -> executable, from the launch file's NODES literal."""
    tree = ast.parse((PKG / "launch" / "tdct.launch.py").read_text(encoding="utf-8"))
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "NODES" for t in n.targets):
            return {row[1]: row[0] for row in ast.literal_eval(n.value)}
    raise AssertionError("no NODES in the launch file")


def _string(node: ast.AST, constants: dict[str, str]) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Name):
        return constants.get(node.id)
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "<i>" for v in node.values)
    return None


def _module_topics(path: Path) -> tuple[set[str], set[str], set[str]]:
    """(published, subscribed, tdct_ros modules imported) of one module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    constants = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
                 and isinstance(n.value, ast.Constant) and isinstance(n.value.value, str)
                 for t in n.targets if isinstance(t, ast.Name)}
    pub: set[str] = set()
    sub: set[str] = set()
    imported: set[str] = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.level == 1:
            names = [n.module] if n.module else [a.name for a in n.names]
            imported.update(m.split(".")[0] for m in names)
        if not isinstance(n, ast.Call) or not isinstance(n.func, ast.Attribute):
            continue
        kind = n.func.attr
        if kind not in ("create_publisher", "create_subscription", "subscribe"):
            continue
        topic = next((s for a in n.args if (s := _string(a, constants)) is not None), None)
        if topic is not None:
            (pub if kind == "create_publisher" else sub).add(_norm(topic))
    return pub, sub, imported


def _node_topics(exe: str) -> tuple[set[str], set[str]]:
    pub: set[str] = set()
    sub: set[str] = set()
    todo, seen = [exe], set()
    while todo:
        mod = todo.pop()
        path = PKG / f"{mod}.py"
        if mod in seen or not path.is_file():
            continue
        seen.add(mod)
        p, s, imported = _module_topics(path)
        pub |= p
        sub |= s
        todo += sorted(imported)
    return pub - COMMON, sub - COMMON


TABLE = _doc_table()


def test_the_table_lists_the_launched_nodes_and_the_runner():
    launched = _launch_nodes()
    documented = {node: row["exe"] for node, row in TABLE.items()}
    assert documented == {**launched, "experiment_runner": "experiment_runner"}


@pytest.mark.parametrize("node", sorted(TABLE))
def test_each_row_lists_the_topics_the_node_creates(node):
    row = TABLE[node]
    pub, sub = _node_topics(row["exe"])
    assert row["pub"] - COMMON == pub, f"{node}: publishes"
    if not row["sub_all"]:
        assert row["sub"] - COMMON == sub, f"{node}: subscribes"
    else:
        assert sub, f"{node}: 'every topic' but no subscription found"
