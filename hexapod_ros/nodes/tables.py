"""The parameters of the nodes other than the drivers (those: nodes.driver_tables), one table each (core.parameters):
what each node declares, with unit, bounds and when it is read. No rclpy here (docs/nodes.md's tables and `--help`
read them).

For a plain node (not a lifecycle node), 'configure' means read at start-up; 'live' ones are taken at run time by the
node's own rules (the guard's limits and the planner's frames refused while a motion is in flight)."""

from __future__ import annotations

import math

from hexapod_ros import names
from hexapod_ros.core.model.kinematics import FK_MAX_ITERATIONS, FK_TOLERANCE
from hexapod_ros.core.motion.arbiter import ArbiterLimits
from hexapod_ros.core.motion.guard import guard_limit_defaults
from hexapod_ros.core.motion.trajectory import MotionLimits
from hexapod_ros.core.parameters import ParamSpec, ParamTable
from hexapod_ros.nodes.common import BASE_FRAME_ID


def _frame_id() -> ParamSpec:
    return ParamSpec("base_frame_id", BASE_FRAME_ID, "frame_id of the base frame in this node's messages", when="start")


def _geometry(text: str = "geometry YAML (units stated in the file); '' = nominal MOOG FCS 5000E") -> ParamSpec:
    return ParamSpec("geometry_file", "", text, when="live")


KINEMATICS_TABLE = ParamTable("kinematics_server", [
    _geometry(),
    _frame_id(),
    ParamSpec("joint_state_topic", names.JOINT_STATES, "sensor_msgs/JointState input, leg lengths in m", when="start"),
    ParamSpec("pose_topic", names.PLATFORM_POSE, "geometry_msgs/PoseStamped output (FK of the joint states)",
              when="start"),
    ParamSpec("joint_state_reliability", "reliable", "QoS reliability of the joint state subscription: reliable "
              "(ros2_control's joint_state_broadcaster default) or best_effort (accepts best-effort drivers, may drop)",
              when="start", choices=("reliable", "best_effort")),
    ParamSpec("fk_tolerance", FK_TOLERANCE, "FK stop rule: largest leg-length residual", "m", 1e-15, 1e-3, "live"),
    ParamSpec("fk_max_iterations", FK_MAX_ITERATIONS, "FK Newton iteration limit", low=1, high=1000, when="live"),
    ParamSpec("marker_rate", 10.0, f"/{names.MARKERS} (MarkerArray of the hexapod at the measured pose); 0 = off",
              "Hz", 0.0, 100.0, "start"),
    ParamSpec("max_pose_rate", 0.0, "solve FK for at most this many joint states per second (0 = every one)", "Hz",
              0.0, 10_000.0, "start"),
])

_g = guard_limit_defaults()
_a = ArbiterLimits()

GUARD_TABLE = ParamTable("workspace_guard", [
    _frame_id(),
    _geometry(),
    ParamSpec("base_joint_half_angle", float(_g["base_joint_half_angle"]), "base Cardan joint cone half-angle",  # type: ignore[arg-type]
              "rad", 0.01, math.pi, "live"),
    ParamSpec("platform_joint_half_angle", float(_g["platform_joint_half_angle"]),  # type: ignore[arg-type]
              "platform Cardan joint cone half-angle", "rad", 0.01, math.pi, "live"),
    ParamSpec("leg_diameter", float(_g["leg_diameter"]), "legs as cylinders of this diameter: least axis "  # type: ignore[arg-type]
              "distance", "m", 0.0, 1.0, "live"),
    ParamSpec("min_singular_value", float(_g["min_singular_value"]), "singularity margin: least sigma_min of the "  # type: ignore[arg-type]
              "normalised Jacobian", "", 0.0, 10.0, "live"),
    ParamSpec("envelope_enabled", bool(_g["envelope_enabled"]), "enforce the user envelope (a cylinder and a tilt)",
              when="live"),
    ParamSpec("envelope_centre_xy", tuple(float(v) for v in _g["envelope_centre_xy"]),  # type: ignore[attr-defined]
              "cylinder axis x, y", "m", length=2, when="live"),
    ParamSpec("envelope_radius", float(_g["envelope_radius"]), "cylinder radius", "m", 0.0, None, "live"),  # type: ignore[arg-type]
    ParamSpec("envelope_z_min", float(_g["envelope_z_min"]), "cylinder bottom", "m", when="live"),  # type: ignore[arg-type]
    ParamSpec("envelope_z_max", float(_g["envelope_z_max"]), "cylinder top", "m", when="live"),  # type: ignore[arg-type]
    ParamSpec("envelope_max_tilt", float(_g["envelope_max_tilt"]), "largest tilt", "rad", 0.0, math.pi, "live"),  # type: ignore[arg-type]
    ParamSpec("setpoint_topic", names.SETPOINT, "the jog stream in (PoseStamped)", when="start"),
    ParamSpec("command_topic", names.LEG_COMMAND, "the jog stream out to the driver (LegSetpoint, sealed)",
              when="start"),
    ParamSpec("seal_key_file", "", "the cell's secret (mode 0600) the guard seals forwarded commands with, the "
              "driver's too; '' = $ROS_HOME/hexapod_ros/cell_seal[_<namespace>].key, drawn when absent", when="start"),
    ParamSpec("stream_gap", _a.stream_gap, "without setpoints this long a setpoint stream has ended (a new motion "
              "after STOP starts after it)", "s", 0.05, 10.0, "start"),
    ParamSpec("stream_max_jump", _a.max_jump, "per leg a setpoint may be off the stream in force (carried on to its "
              "stamp): more is a second stream, refused", "m", 1e-5, 0.05, "start"),
    ParamSpec("driver_connect_timeout", 5.0, f"a checked trajectory segment waits this long for a joint driver to "
              f"subscribe to {names.LEG_TRAJECTORY} (discovery across hosts takes seconds), then is dropped", "s",
              0.0, 3599.0, "live"),
])

_m = MotionLimits()
_UNITS = {"linear_velocity": "m/s", "linear_acceleration": "m/s^2", "linear_jerk": "m/s^3", "angular_velocity": "rad/s",
          "angular_acceleration": "rad/s^2", "angular_jerk": "rad/s^3", "leg_velocity": "m/s",
          "leg_acceleration": "m/s^2", "leg_jerk": "m/s^3"}
#: the planner's default motion limits (a goal may ask for less)
LIMIT_FIELDS = ("linear_velocity", "linear_acceleration", "linear_jerk", "angular_velocity", "angular_acceleration",
                "angular_jerk", "leg_velocity", "leg_acceleration")

PLANNER_TABLE = ParamTable("trajectory_planner", [
    _frame_id(),
    _geometry("geometry YAML; '' = nominal MOOG FCS 5000E"),
    ParamSpec("sample_rate", 100.0, "samples per second of the handed-over trajectory (the driver interpolates them, "
              "cubic Hermite, at its servo rate)", "Hz", 100.0, 2000.0, "start"),
    *(ParamSpec(n, float(getattr(_m, n)), "default limit (a goal may ask for less)", _UNITS[n], 1e-9, None, "live")
      for n in LIMIT_FIELDS),
    ParamSpec("leg_jerk", _m.leg_jerk, "point-to-point moves", "m/s^3", 1e-9, None, "live"),
    ParamSpec("blend_radius", 0.0, "default LINEAR corner blend", "m", 0.0, 1.0, "live"),
    ParamSpec("path_tolerance", 0.5e-3, "largest leg tracking error while moving (more aborts the motion)", "m", 0.0,
              0.1, "live"),
    ParamSpec("goal_tolerance", 0.1e-3, "largest leg error at the end", "m", 0.0, 0.1, "live"),
    ParamSpec("goal_time_tolerance", 0.5, "after the planned end", "s", 0.0, 60.0, "live"),
    ParamSpec("work_frame", (0.0,) * 6, "work frame in base: x, y, z (m), phi, theta, sigma (rad)", "m, rad", length=6,
              when="live"),
    ParamSpec("tool_frame", (0.0,) * 6, "TCP / pivot in platform: x, y, z (m), phi, theta, sigma (rad)", "m, rad",
              length=6, when="live"),
    ParamSpec("require_guard", True, "refuse goals when the guard cannot check them", when="live"),
    ParamSpec("guard_timeout", 3.0, "to wait for the guard's check", "s", 0.1, 60.0, "live"),
    ParamSpec("feedback_rate", 20.0, "of the action's feedback", "Hz", 1.0, 1000.0, "start"),
    ParamSpec("segment_duration", 0.5, "of trajectory per segment", "s", 0.05, 10.0, "live"),
    ParamSpec("queue_ahead", 1.5, "a segment is sent when its first sample is this far ahead of the clock (the stall "
              "the cell rides through; also how far a motion goes on after the planner dies)", "s", 0.2, 30.0, "live"),
    ParamSpec("start_delay", 0.3, "from sending the first segment to its first sample", "s", 0.02, 5.0, "live"),
    ParamSpec("stop_lead", 0.25, "ahead of the clock at which a stop segment replaces the queue (cancel, path "
              "tolerance)", "s", 0.02, 5.0, "live"),
    ParamSpec("guard_connect_timeout", 5.0, f"a goal waits this long for the workspace_guard to subscribe to "
              f"{names.POSE_TRAJECTORY}", "s", 0.0, 3599.0, "live"),
    ParamSpec("driver_state_timeout", 1.0, f"an older /{names.DRIVER_STATE} = no driver", "s", 0.05, 60.0, "live"),
])

#: the recorder's default topics: the campaign's record (relative: in the recorder's namespace)
DEFAULT_TOPICS = (
    names.JOINT_STATES, names.POSE_TRAJECTORY, names.SETPOINT, names.DRIVER_STATE, names.SAFETY_STATE,
    names.TRACKER_MEASUREMENTS, names.CALIBRATION_EVENTS, names.CELL_TEMPERATURE, names.DIAGNOSTICS,
)

RECORDER_TABLE = ParamTable("recorder", [
    ParamSpec("topics", DEFAULT_TOPICS, "topics to record (relative names: in the recorder's namespace); add "
              "hexapod/platform_pose, ...", when="start"),
    ParamSpec("bag_dir", "bags", "directory of the run bags", when="start"),
    ParamSpec("run_id", "", "bag name (a plain directory name); '' = run-<UTC date-time>", when="start"),
    ParamSpec("compression", "zstd", "MCAP chunk compression", when="start", choices=("zstd", "none")),
])
