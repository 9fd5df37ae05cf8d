"""Both packages build with colcon as on a real Jazzy install, and a node starts the way
`ros2 run hexapod_ros kinematics_server` finds it (ament index package prefix, then
lib/hexapod_ros/<executable>)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from conftest import VENV_BIN, ColconBuild, NodeProcess, call_service

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

rclpy = pytest.importorskip("rclpy")
from hexapod_interfaces.srv import SolveIK  # noqa: E402

VENV = VENV_BIN.parent


@pytest.fixture(scope="module")
def install_space() -> Path:
    """Both packages built with colcon as on a real Jazzy install; the build starts at collection
    (conftest.ColconBuild) and runs while the core tests do."""
    return ColconBuild.install_space()


def sourced(install: Path, command: str) -> list[str]:
    return ["bash", "-c", f"source {install}/setup.bash && {command}"]


def test_layout_of_install_space(install_space: Path) -> None:
    exe = install_space / "hexapod_ros" / "lib" / "hexapod_ros" / "kinematics_server"
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert (install_space / "hexapod_ros/share/ament_index/resource_index/packages/hexapod_ros").is_file()
    assert (install_space / "hexapod_ros/share/hexapod_ros/config/moog_5000e.yaml").is_file()
    assert (install_space / "hexapod_interfaces/share/hexapod_interfaces/srv/SolveIK.srv").is_file()
    # the operator console's page is package data: it must be installed with the modules
    assert (install_space / "hexapod_ros/lib/hexapod_ros/operator_console").is_file()
    pages = list(install_space.glob("hexapod_ros/lib/python3*/site-packages/hexapod_ros/console_static/index.html"))
    assert len(pages) == 1, sorted(str(p) for p in install_space.rglob("console_static*"))


def test_node_started_like_ros2_run(install_space: Path, rclpy_node: Any, tmp_path: Path) -> None:
    find = ("python -c \"import os; from ament_index_python.packages import get_package_prefix; "
            "print(os.path.join(get_package_prefix('hexapod_ros'), 'lib', 'hexapod_ros', 'kinematics_server'))\"")
    # run outside the checkout: `python -c` puts the working directory first on sys.path
    res = subprocess.run(sourced(install_space, find), capture_output=True, text=True, timeout=60, cwd=tmp_path,
                         env=dict(os.environ, PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}"))
    assert res.returncode == 0, res.stderr
    exe = Path(res.stdout.strip())
    assert exe.parent.parent.parent == install_space / "hexapod_ros"
    # the node runs from the install space (its modules, its share/config), not from the checkout
    check = ("python -c \"import hexapod_ros.resources as r, hexapod_interfaces; "
             "print(r.__file__); print(r.default_geometry_file()); print(hexapod_interfaces.__file__)\"")
    where = subprocess.run(sourced(install_space, check), capture_output=True, text=True, timeout=60, cwd=tmp_path,
                           env=dict(os.environ, PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}"))
    assert all(line.startswith(str(install_space)) for line in where.stdout.split()), where.stdout + where.stderr

    node = NodeProcess(sourced(install_space, f"cd {tmp_path} && exec {exe}"), tmp_path / "ks.log",
                       env=dict(os.environ, PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}"))
    try:
        cli = rclpy_node.create_client(SolveIK, "/hexapod/kinematics/solve_ik")
        assert cli.wait_for_service(timeout_sec=30.0), node.log()
        req = SolveIK.Request()
        req.pose.position.z = 1.1769
        resp = call_service(rclpy_node, cli, req)
        assert resp is not None and resp.reachable
        assert all(abs(v - 1.397) < 1e-4 for v in resp.leg_lengths)
        rclpy_node.destroy_client(cli)
    finally:
        assert node.stop() == 0, node.log()
    assert str(install_space / "hexapod_ros" / "share" / "hexapod_ros" / "config") in node.log()
