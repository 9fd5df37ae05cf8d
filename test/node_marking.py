"""Which tests start nodes (and so must carry the `node` marker), read from the test files' source.

A test starts nodes when its body, or a fixture it asks for (defined in its module or in conftest.py, followed
through the fixtures those ask for), builds a Cell or a NodeProcess, asks for the rclpy_node fixture, creates
an rclpy node, starts a node executable by name, or runs `hexapod cell | demo | campaign`."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from hexapod_ros.nodes import NODE_EXECUTABLES

_EXECUTABLES = (*NODE_EXECUTABLES, "joint_driver_linuxcnc", "operator_console")
_STARTS = re.compile(
    r"\bCell\(|\bNodeProcess\(|rclpy\.create_node\(|rclpy\.init\(|\brun_node\("
    + "".join(rf'|VENV_BIN / "{name}"\),' for name in _EXECUTABLES)  # argv[0] of a process
    + r'|VENV_BIN / "hexapod"\)?, "(cell|demo|campaign)"|"hexapod", "(cell|demo|campaign)"')


def _fixtures(tree: ast.Module, source: str) -> dict[str, tuple[str, list[str]]]:
    """name -> (source, argument names) of the module's fixtures."""
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and any("fixture" in ast.unparse(d) for d in node.decorator_list):
            out[node.name] = (ast.get_source_segment(source, node) or "", [a.arg for a in node.args.args])
    return out


def _marked(decorators: list[ast.expr]) -> bool:
    return any("mark.node" in ast.unparse(d) for d in decorators)


def unmarked_node_tests(conftest: Path, files: list[Path]) -> list[str]:
    """'module::test' of every test in `files` that starts nodes without the node marker (its module's or its
    own); `conftest`: the conftest.py whose fixtures the files share."""
    ctree = ast.parse(conftest.read_text())
    shared = _fixtures(ctree, conftest.read_text())
    found = []
    for path in sorted(files):
        source = path.read_text()
        tree = ast.parse(source)
        fixtures = {**shared, **_fixtures(tree, source)}
        module_marked = any(isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "pytestmark"
                                                               for t in n.targets) and "mark.node" in ast.unparse(n.value)
                            for n in tree.body)
        for node in tree.body:
            if not (isinstance(node, ast.FunctionDef) and node.name.startswith("test_")):
                continue
            if module_marked or _marked(node.decorator_list):
                continue
            texts, seen, todo = [ast.get_source_segment(source, node) or ""], set(), [a.arg for a in node.args.args]
            while todo:
                name = todo.pop()
                if name in seen:
                    continue
                seen.add(name)
                if name == "rclpy_node":
                    texts.append("rclpy.create_node(")
                if name in fixtures:
                    texts.append(fixtures[name][0])
                    todo.extend(fixtures[name][1])
            if any(_STARTS.search(t) for t in texts):
                found.append(f"{path.name}::{node.name}")
    return found
