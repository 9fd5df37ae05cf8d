"""Pieces shared by the nodes: loading a geometry file into a kinematics model."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hexapod_ros.core.geometry import GeometryError, load_geometry
from hexapod_ros.core.kinematics import Kinematics
from hexapod_ros.resources import default_geometry_file


@dataclass
class Model:
    """A loaded geometry, its kinematics and the file it came from."""

    kin: Kinematics
    path: Path


def load_model(path: str) -> Model:
    """Load a geometry file (empty = nominal MOOG 5000E) into a kinematics model; GeometryError on refusal."""
    p = Path(path) if path else default_geometry_file()
    geom = load_geometry(p)
    try:
        kin = Kinematics(geom)
    except ValueError as exc:
        raise GeometryError(f"geometry file '{p}': {exc}") from None
    return Model(kin, p.resolve())


def run_node(factory: Callable[[], Any], name: str, args: list[str] | None = None) -> int:
    """rclpy.init, build the node (a refused configuration exits 2 with its reason), spin until
    Ctrl-C or shutdown, then clean up. The body of every node's main()."""
    import rclpy
    import rclpy.utilities
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    try:
        node = factory()
    except (GeometryError, ValueError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        if rclpy.utilities.ok():
            rclpy.shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy can fail to take a message while Ctrl-C tears the context down under load
        # (ros/joint_state_publisher#117); only then is it a clean exit
        if rclpy.utilities.ok():
            raise
    finally:
        node.destroy_node()
        if rclpy.utilities.ok():
            rclpy.shutdown()
    return 0
