"""Pieces shared by the nodes: loading a geometry file into a kinematics model."""

from __future__ import annotations

import sys
import threading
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


class StreamLane:
    """A second, bare node spun by its own single-threaded executor on a daemon thread, for one
    high-rate stream (the guard's setpoints, the driver's commands).

    rclpy's executor rebuilds its wait set from every entity of its nodes at each wake-up. A 250 Hz
    subscription on a node that also carries a dozen services (its own, the parameter services,
    lifecycle) paid about 1 ms of CPU per message here, and a slow service call or a burst of
    timers delayed the stream behind it. The lane's node has no parameter services and no rosout,
    so each message costs only its own callback, and nothing else on the node waits in front of it.
    """

    def __init__(self, name: str) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.node = Node(name, start_parameter_services=False, enable_rosout=False)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _spin(self) -> None:
        import rclpy.utilities
        from rclpy.executors import ExternalShutdownException

        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass
        except RuntimeError:
            if rclpy.utilities.ok():
                raise

    def close(self) -> None:
        """Stop the lane's executor and destroy its node (idempotent)."""
        if self._executor is None:
            return
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=1.0)
        self.node.destroy_node()
        self._executor = None  # type: ignore[assignment]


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
