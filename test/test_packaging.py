"""Issue 28 §5: package.xml declares every package the code imports (so `rosdep install` brings them on a ROS
machine): a rosdep key where rosdistro has one, a `<!-- pip: NAME -->` note (pinned in requirements.txt) where
it has none, and nothing it does not import. The imports are read from the source (ast), not from a list."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: import name -> how package.xml names it (a rosdep key, or pip:NAME); a ROS package's key is its own name
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "numba": "python3-numba", "fastapi": "python3-fastapi",
               "uvicorn": "python3-uvicorn", "rosbags": "python3-rosbags-pip", "ruckig": "pip:ruckig",
               "zstandard": "pip:zstandard", "lz4": "pip:lz4", "threadpoolctl": "pip:threadpoolctl"}
ROS_PACKAGES = {"rclpy", "hexapod_interfaces", "geometry_msgs", "sensor_msgs", "std_msgs", "std_srvs", "diagnostic_msgs",
                "visualization_msgs", "action_msgs", "rcl_interfaces", "ament_index_python",
                "trajectory_msgs", "builtin_interfaces"}


def imported_packages() -> set[str]:
    """Top-level names of every absolute import in hexapod_ros/, the standard library and the project left out."""
    names = set()
    for path in (ROOT / "hexapod_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in ("hexapod_ros", "__future__")}


def declared() -> tuple[set[str], set[str]]:
    """(exec_depend keys, pip notes) of package.xml."""
    text = (ROOT / "package.xml").read_text()
    keys = {e.text.strip() for e in ET.fromstring(text).iter("exec_depend") if e.text}
    return keys, set(re.findall(r"<!--\s*pip:\s*([A-Za-z0-9_.-]+)", text))


def test_every_import_is_declared_and_every_declaration_imported() -> None:
    keys, pips = declared()
    have = keys | {f"pip:{n}" for n in pips}
    wanted = {}
    for name in sorted(imported_packages()):
        assert name in PYTHON_KEYS or name in ROS_PACKAGES, f"{name} is imported: give it a key in package.xml and here"
        wanted[name] = PYTHON_KEYS.get(name, name)
    missing = sorted(f"{n} ({k})" for n, k in wanted.items() if k not in have)
    assert not missing, f"imported, not in package.xml: {missing}"
    stale = sorted(have - set(wanted.values()))
    assert not stale, f"in package.xml, imported nowhere: {stale}"


def test_the_pip_only_packages_are_pinned() -> None:
    _, pips = declared()
    pinned = {line.split("==")[0].strip().lower() for line in (ROOT / "requirements.txt").read_text().splitlines()
              if "==" in line and not line.startswith("#")}
    assert pips and pips <= pinned, sorted(pips - pinned)
