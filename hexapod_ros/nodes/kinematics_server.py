"""kinematics_server: IK, FK, Jacobian and singularity measures of the loaded geometry over ROS 2.

Services (SI units):
  /hexapod/kinematics/solve_ik       hexapod_interfaces/srv/SolveIK
  /hexapod/kinematics/solve_fk       hexapod_interfaces/srv/SolveFK
  /hexapod/kinematics/load_geometry  hexapod_interfaces/srv/LoadGeometry
Topics:
  in  /hexapod/joint_states    sensor_msgs/JointState (leg_1..leg_6 positions = leg lengths, m)
  out /hexapod/platform_pose   geometry_msgs/PoseStamped (FK of each joint state, seeded with the last)
  out /hexapod/markers         visualization_msgs/MarkerArray (base, platform, legs coloured by stroke) at
                               marker_rate while the platform moves, at 1 Hz at rest

Parameters (config/kinematics_server.yaml): geometry_file, base_frame_id, joint_state_topic,
pose_topic, fk_tolerance, fk_max_iterations. Setting geometry_file at run time loads it; a bad
file is refused with its reason and the old geometry stays.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from hexapod_interfaces.srv import LoadGeometry, SolveFK, SolveIK
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from hexapod_ros import names
from hexapod_ros.core.errors import GeometryError, HexapodError, RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.model.kinematics import FKResult, FKStatus
from hexapod_ros.core.model.orientation import matrix_to_tt
from hexapod_ros.nodes.common import (
    follow_cell_temperature,
    load_model,
    run_node,
    service_qos,
    set_geometry_parameter,
)
from hexapod_ros.nodes.conversions import (
    arrays_to_pose,
    joint_state_lengths,
    leg_lengths_from_request,
    pose_to_arrays,
    quaternion_of,
)
from hexapod_ros.nodes.markers import hexapod_markers
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id
from hexapod_ros.nodes.tables import KINEMATICS_TABLE
from hexapod_ros.nodes.wire import JointStateReader, PoseStampedWire


class KinematicsServer(Node):
    """Thin ROS shell over hexapod_ros.core.model.kinematics."""

    def __init__(self) -> None:
        super().__init__("kinematics_server")
        unknown = declare_table(self, KINEMATICS_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of kinematics_server (ignored): {', '.join(unknown)}")
        self._base_frame = read_base_frame_id(self)

        self._cell_temperature = follow_cell_temperature(self)  # a compensated model scales by it
        self._model = load_model(self.get_parameter("geometry_file").value, self._cell_temperature)
        self._log_geometry("loaded")
        self._seed_p = self._model.kin.home_position.copy()
        self._seed_r = self._model.kin.home_rotation.copy()
        self._bad_joint_states = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.create_service(SolveIK, names.SOLVE_IK, self._solve_ik, qos_profile=service_qos())
        self.create_service(SolveFK, names.SOLVE_FK, self._solve_fk, qos_profile=service_qos())
        self.create_service(LoadGeometry, names.KINEMATICS_LOAD_GEOMETRY, self._load_geometry, qos_profile=service_qos())
        self._pose_pub = self.create_publisher(PoseStamped, self.get_parameter("pose_topic").value, 10)
        rate = float(self.get_parameter("marker_rate").value)
        self._marker_period = 1.0 / rate if rate > 0 else float("inf")
        self._last_marker = -float("inf")
        self._marker_pub = self.create_publisher(MarkerArray, names.MARKERS, 1)
        rate_p = float(self.get_parameter("max_pose_rate").value)
        self._pose_period = 1.0 / rate_p if rate_p > 0 else 0.0
        self._last_pose = -float("inf")
        rel = str(self.get_parameter("joint_state_reliability").value)  # one of the two (the table checked it)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE if rel == "reliable"
                         else ReliabilityPolicy.BEST_EFFORT)
        # raw: the joint states arrive as bytes, read by nodes.wire (rclpy's message conversion is most
        # of what a 100 Hz topic costs); the pose goes out the same way
        self._js_reader = JointStateReader(LEG_NAMES)
        self._pose_wire: PoseStampedWire | None = None
        self._last_rho: np.ndarray | None = None
        self._last_fk: FKResult | None = None
        self._marker_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.create_subscription(JointState, self.get_parameter("joint_state_topic").value, self._on_joint_state, qos,
                                 raw=True)

    # ---------------------------------------------------------------- geometry
    def _log_geometry(self, verb: str) -> None:
        k = self._model.kin
        self.get_logger().info(
            f"{verb} geometry '{k.geometry.name}' from {self._model.path}; home P = "
            f"({k.home_position[0] * 1e3:.3f}, {k.home_position[1] * 1e3:.3f}, {k.home_position[2] * 1e3:.3f}) mm"
        )

    def _swap_model(self, path: str) -> tuple[bool, str]:
        try:
            model = load_model(path, self._cell_temperature)
        except GeometryError as exc:
            self.get_logger().error(f"geometry refused, keeping '{self._model.kin.geometry.name}': {exc}")
            return False, str(exc)
        self._model = model
        self._seed_p = model.kin.home_position.copy()
        self._seed_r = model.kin.home_rotation.copy()
        self._last_rho = self._last_fk = self._marker_pose = None  # the same legs are another pose now
        self._log_geometry("loaded")
        return True, f"loaded geometry '{model.kin.geometry.name}' from {model.path}"

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        why = check_changes(KINEMATICS_TABLE, {prm.name: prm.value for prm in params})
        if why:
            return SetParametersResult(successful=False, reason=why)
        for prm in params:
            if prm.name == "geometry_file":
                ok, msg = self._swap_model(str(prm.value))
                if not ok:
                    return SetParametersResult(successful=False, reason=msg)
        return SetParametersResult(successful=True)

    def _load_geometry(self, req: LoadGeometry.Request, resp: LoadGeometry.Response) -> LoadGeometry.Response:
        ok, why = set_geometry_parameter(self, req.path)  # through geometry_file: the parameter names what is loaded
        resp.success = ok
        resp.message = f"loaded geometry '{self._model.kin.geometry.name}' from {self._model.path}" if ok else why
        resp.geometry_name = self._model.kin.geometry.name
        resp.geometry_file = str(self._model.path)
        return resp

    # ---------------------------------------------------------------- services
    def _solve_ik(self, req: SolveIK.Request, resp: SolveIK.Response) -> SolveIK.Response:
        kin = self._model.kin
        try:
            p, r = pose_to_arrays(req.pose)
        except RequestError as exc:
            resp.valid, resp.reachable, resp.message = False, False, str(exc)
            return resp
        try:
            ik = kin.inverse(p[None], r[None])
            jac = kin.jacobian_of(ik, p[None])
            sm = kin.singularity_of(jac)
            phi, theta, sigma = matrix_to_tt(r)
        except RequestError as exc:  # e.g. tilt of 180 deg
            resp.valid, resp.reachable, resp.message = False, False, f"pose: {exc}"
            return resp
        resp.valid = True
        resp.leg_lengths = self._model.command(ik.lengths[0]).tolist()
        resp.leg_status = [int(v) for v in ik.leg_status[0]]
        resp.stroke_margin = ik.stroke_margin[0].tolist()
        resp.violations = kin.violations(ik)
        resp.reachable = bool(ik.reachable[0])
        resp.message = "" if resp.reachable else "; ".join(resp.violations)
        resp.jacobian = jac[0].ravel().tolist()
        resp.jacobian_det_sign = int(sm.det_sign[0])
        resp.min_singular_value = float(sm.min_singular_value[0])
        resp.condition_number = float(sm.condition_number[0])
        resp.length_scale = float(sm.length_scale)
        resp.azimuth, resp.tilt, resp.torsion = float(phi), float(theta), float(sigma)
        return resp

    def _solve_fk(self, req: SolveFK.Request, resp: SolveFK.Response) -> SolveFK.Response:
        kin = self._model.kin
        try:
            rho = self._model.real(leg_lengths_from_request(req.leg_lengths))
            if req.use_seed:
                seed_p, seed_r = pose_to_arrays(req.seed, "seed")
            else:
                seed_p, seed_r = self._seed_p, self._seed_r
        except RequestError as exc:
            resp.success, resp.status, resp.message = False, int(FKStatus.INVALID_INPUT), str(exc)
            resp.residual = float("nan")
            return resp
        res = self._fk(rho, seed_p, seed_r)
        resp.success = bool(res.success[0])
        resp.status = int(res.status[0])
        resp.iterations = int(res.iterations[0])
        resp.residual = float(res.residual[0])
        resp.message = res.message()
        if resp.status == FKStatus.OUTSIDE_STROKE:
            g = kin.geometry
            resp.message += ": " + ", ".join(
                f"leg_{i + 1} {rho[i]:.6f} m not in [{g.stroke_min[i]:.6f}, {g.stroke_max[i]:.6f}] m"
                for i in range(6) if not g.stroke_min[i] <= rho[i] <= g.stroke_max[i]
            )
        if resp.success:
            arrays_to_pose(res.position[0], res.rotation[0], resp.pose)
            phi, theta, sigma = matrix_to_tt(res.rotation[0])
            resp.azimuth, resp.tilt, resp.torsion = float(phi), float(theta), float(sigma)
        return resp

    def _fk(self, rho: np.ndarray, seed_p: np.ndarray, seed_r: np.ndarray) -> FKResult:
        kin = self._model.kin
        tol = float(self.get_parameter("fk_tolerance").value)
        it = int(self.get_parameter("fk_max_iterations").value)
        res = kin.forward(rho, seed_p, seed_r, tolerance=tol, max_iterations=it)
        if not res.success[0] and res.status[0] != FKStatus.OUTSIDE_STROKE:
            # the seed may be far away (first message, a jump): try once more from home
            res_home = kin.forward(rho, tolerance=tol, max_iterations=it)
            if res_home.success[0]:
                return res_home
        return res

    # ---------------------------------------------------------------- joint states -> pose
    def _on_joint_state(self, data: bytes) -> None:
        if self._pose_period > 0:  # decimated: at most max_pose_rate poses per second
            now = self.get_clock().now().nanoseconds * 1e-9
            if now - self._last_pose < self._pose_period:
                return
            self._last_pose = now
        try:
            sec, nanosec, names, positions = self._js_reader.read(data)
            rho = self._model.real(joint_state_lengths(names, positions))
        except HexapodError as exc:
            self._bad_joint_states += 1
            self.get_logger().warning(f"ignored joint state ({self._bad_joint_states} so far): {exc}",
                                      throttle_duration_sec=1.0)
            return
        if self._last_fk is not None and self._last_rho is not None and np.array_equal(rho, self._last_rho):
            res = self._last_fk  # the legs have not moved: the same pose
        else:
            res = self._fk(rho, self._seed_p, self._seed_r)
            if not res.success[0]:
                self.get_logger().warning(f"no platform pose for joint state: {res.message()}",
                                          throttle_duration_sec=1.0)
                return
            self._last_rho, self._last_fk = rho, res
        p, r = res.position[0], res.rotation[0]
        self._seed_p, self._seed_r = p, r
        if not (sec or nanosec):
            sec, nanosec = self.get_clock().now().seconds_nanoseconds()
        frame = self._base_frame
        if self._pose_wire is None or self._pose_wire.frame_id != frame:
            self._pose_wire = PoseStampedWire(frame)
        self._pose_pub.publish(self._pose_wire.write(sec, nanosec, p, quaternion_of(r)))
        self._publish_markers(p, r, rho, frame, sec, nanosec)

    def _publish_markers(self, p: np.ndarray, r: np.ndarray, rho: np.ndarray, frame: str, sec: int,
                         nanosec: int) -> None:
        """At marker_rate while the platform moves (more than 1 um or 1 urad); at 1 Hz at rest."""
        now = self.get_clock().now().nanoseconds * 1e-9
        since = now - self._last_marker
        if since < self._marker_period:
            return
        last = self._marker_pose
        moved = last is None or np.max(np.abs(p - last[0])) > 1e-6 or np.max(np.abs(r - last[1])) > 1e-6
        if not moved and since < max(1.0, self._marker_period):
            return
        self._last_marker, self._marker_pose = now, (p, r)
        stamp = Time(sec=sec, nanosec=nanosec)
        self._marker_pub.publish(hexapod_markers(self._model.kin.geometry, p, r, rho, frame, stamp))


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(KINEMATICS_TABLE, args)
    return run_node(KinematicsServer, "kinematics_server", args)


if __name__ == "__main__":
    raise SystemExit(main())
