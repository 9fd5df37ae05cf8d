"""The house: core/ packages import only downwards, no module imports in a cycle, core/ has no rclpy."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "hexapod_ros"
#: core's packages from the bottom up; a package may import itself, the shared modules and those below it
LAYERS = ["model", "metrology", "workspace", "motion", "calibration", "sim", "console", "performance", "controller"]
SHARED = {"errors", "types", "config_file", "kernels", "compiled", "violation_bits", "parameters", "stamps"}
ALLOWED_BELOW = {"workspace": {"model", "metrology"}, "motion": {"model", "metrology"},
                 "console": {"model", "motion"},
                 # the pose test measures the cell with the calibration's metrology (its campaign data and
                 # frames), in the workspace's test cube, through the guard: never the simulator or the console
                 "performance": {"model", "metrology", "workspace", "motion", "calibration"},
                 # a controller's configuration is written from the model alone; the drive state machine runs the
                 # motion's trajectory queue over a backend: the simulated actuators (sim) or a controller's stream
                 "controller": {"model", "motion", "sim"}}


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from pkg import mod` depends on pkg.mod (resolved to pkg when it is a name, not a module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m.startswith("hexapod_ros") or m.split(".")[0] in ("rclpy", "rosbags", "mcap")}


def _module(path: Path) -> str:
    return ".".join(("hexapod_ros", *path.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(".__init__")


def test_core_packages_import_only_downwards() -> None:
    bad = []
    for path in (PACKAGE / "core").rglob("*.py"):
        rel = path.relative_to(PACKAGE / "core").parts
        own = rel[0] if len(rel) > 1 else None
        for mod in _imports(path):
            parts = mod.split(".")
            if parts[0] != "hexapod_ros":
                bad.append((str(path), mod))  # rclpy, rosbags, mcap: never in core
                continue
            if parts[1] != "core":
                bad.append((str(path), mod))  # core imports nothing of nodes, bag or the CLI
                continue
            target = parts[2] if len(parts) > 2 else ""
            if target in SHARED or (own is None and target in SHARED):
                continue
            if own is None:
                bad.append((str(path), mod))  # a shared module imports only shared modules
            elif target != own:
                below = set(LAYERS[: LAYERS.index(own)])
                if own in ALLOWED_BELOW:
                    below = ALLOWED_BELOW[own]
                if target not in below:
                    bad.append((str(path), mod))
    assert not bad, "imports that point up or out of core:\n" + "\n".join(f"{p}: {m}" for p, m in bad)


def test_no_import_cycles() -> None:
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        graph[_module(path)] = {m for m in _imports(path) if m.startswith("hexapod_ros")}
    modules = set(graph)

    def resolve(m: str) -> str | None:
        while m and m not in modules:
            m = m.rpartition(".")[0]
        return m or None

    edges = {m: {r for d in deps if (r := resolve(d)) and r != m and r != "hexapod_ros"} for m, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in edges.get(m, ()):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(d):], d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)


def test_nothing_cites_a_file_outside_the_repository() -> None:
    root = PACKAGE.parent
    texts = [*PACKAGE.rglob("*.py"), *(root / "test").glob("*.py"), root / "README.md", *(root / "docs").glob("*.md")]
    needles = ("DESIGN" + ".md", "../" + "shared")  # spelled in pieces so that this file does not cite them
    bad = [str(p) for p in texts if any(n in p.read_text() for n in needles)]
    assert not bad, f"cite what is in the repository instead: {bad}"


def test_every_test_that_starts_nodes_is_marked_node(tmp_path: Path) -> None:
    """Issue 28 §5: `make test-fast` (-m "not node") must not start the cell. A test that starts nodes (a Cell,
    a NodeProcess, rclpy, a node executable, `hexapod cell|demo|campaign`, directly or through its fixtures)
    carries the marker, by its module's pytestmark or its own decorator."""
    import sys

    test_dir = Path(__file__).resolve().parent
    sys.path.insert(0, str(test_dir))
    from node_marking import unmarked_node_tests

    conftest = test_dir / "conftest.py"
    assert unmarked_node_tests(conftest, list(test_dir.glob("test_*.py"))) == []
    # the checker sees one: a test that builds a Cell, one that asks for rclpy_node, without the marker
    probe = tmp_path / "test_unmarked_probe.py"
    cell = "Ce" + "ll"  # (spelt apart: this test itself starts nothing)
    probe.write_text(f"from hexapod_ros.cli.cell import {cell}\n\n\ndef test_cell() -> None:\n    {cell}()\n\n\n"
                     "def test_dds(rclpy_node) -> None:\n    pass\n\n\ndef test_math() -> None:\n    pass\n")
    assert ast.parse(probe.read_text())
    assert unmarked_node_tests(conftest, [probe]) == ["test_unmarked_probe.py::test_cell",
                                                      "test_unmarked_probe.py::test_dds"]


def test_the_step_names_are_written_once() -> None:
    """Issue 28 §3: the calibration steps' names are listed once (core.calibration.data.STEPS); the CLI, the nodes
    and the console derive them, the page from the server's snapshot."""
    listing = re.compile(r"""["']register_station["'],\s*["']base_joints["']|REGISTER_STATION,\s*BASE_JOINTS""")
    files = [p for p in PACKAGE.rglob("*") if p.suffix in (".py", ".js", ".html")]
    hits = sorted(str(p.relative_to(PACKAGE)) for p in files if listing.search(p.read_text(errors="replace")))
    assert hits == ["core/calibration/data.py"], hits


#: string literals equal to a step's name that name something else: the geometry file's keys, the report's actuator
#: model section
_NOT_STEPS = {"core/model/geometry.py": {"base_joints", "platform_joints"}, "cli/calibration_report.py": {"actuators"}}


def test_no_module_writes_a_step_name_as_a_literal() -> None:
    """Issue 38 §4: every step's name is a constant of core.calibration.data; no other module writes one."""
    from hexapod_ros.core.calibration.data import ALL_STEPS

    hits = []
    for path in PACKAGE.rglob("*.py"):
        rel = str(path.relative_to(PACKAGE))
        if rel == "core/calibration/data.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and node.value in ALL_STEPS and node.value not in _NOT_STEPS.get(rel, ()):
                hits.append(f"{rel}:{node.lineno}: {node.value!r}")
    assert not hits, hits


#: a string that is a topic, service or action name of the cell, whole
_CELL_NAME = re.compile(r"/?(hexapod|tracker)/[a-z_]+(/[a-z_]+)*")


def _name_literals(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Constant) and isinstance(node.value, (str, bytes)):
            text = node.value.decode("latin-1") if isinstance(node.value, bytes) else node.value
            if _CELL_NAME.fullmatch(text):
                out.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {text!r}")
    return out


def test_the_topic_and_service_names_are_written_once() -> None:
    """Issue 28 §3: every topic, service and action name of the cell is written once, in hexapod_ros/names.py;
    the nodes, the CLI and the bag reader use its constants. (core may not import it: the seal's channel names
    are checked against it below.)"""
    found = [hit for p in PACKAGE.rglob("*.py") if p.name != "names.py" and "core" not in p.relative_to(PACKAGE).parts
             for hit in _name_literals(p)]
    assert not found, "names written outside hexapod_ros/names.py:\n" + "\n".join(found)
    # the probe can fail: a plain literal is found
    assert _name_literals(PACKAGE / "names.py"), "the probe finds no name in names.py itself"


def test_the_seal_signs_the_channels_the_guard_publishes_on() -> None:
    from hexapod_ros import names
    from hexapod_ros.core.motion import seal

    assert seal.CHANNEL_SETPOINT.decode() == names.LEG_COMMAND
    assert seal.CHANNEL_SEGMENT.decode() == names.LEG_TRAJECTORY


def test_the_readme_lists_every_subcommand() -> None:
    """Issue 38 §5: the README's command-line section names every `hexapod` subcommand."""
    from hexapod_ros.cli.app import build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    readme = (PACKAGE.parent / "README.md").read_text()
    missing = [name for name in sub.choices if f"`hexapod {name}" not in readme]
    assert not missing, missing
