"""The parameters of the nodes other than the drivers (those: nodes.driver_tables), one table each (core.parameters):
what each node declares, with unit, bounds and when it is read. No rclpy here (docs/nodes.md's tables and `--help`
read them).

For a plain node (not a lifecycle node), 'configure' means read at start-up; 'live' ones are taken at run time by the
node's own rules (the guard's limits and the planner's frames refused while a motion is in flight)."""

from __future__ import annotations

import math

from hexapod_ros import names
from hexapod_ros.core.calibration.campaign import STEP_REPEATS
from hexapod_ros.core.calibration.data import POSE_TEST
from hexapod_ros.core.calibration.design import DEFAULT_REGION
from hexapod_ros.core.metrology.tracker import TrackerErrorModel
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

#: points kept by the tracker ingester's measurement publisher until acknowledged
TRACKER_HISTORY_DEPTH = 100_000
#: where the tracker ingester's measurements come from
TRACKER_SOURCES = ("simulated", "file", "stream", "t2sa", "operator")
_t = TrackerErrorModel()

TRACKER_TABLE = ParamTable("tracker_ingester", [
    _frame_id(),
    ParamSpec("source", "simulated", "where measurements come from: the simulated tracker, a point file, a stream "
              "adapter, SpatialAnalyzer's T2SA interface, or the operator's hands", choices=TRACKER_SOURCES),
    ParamSpec("target_layout_file", "", "the cell's targets (config/targets.yaml's format, m); '' = the built-in "
              "layout"),
    ParamSpec("t2sa_address", "", "HOST:PORT of SpatialAnalyzer's T2SA interface (source t2sa)"),
    ParamSpec("t2sa_collection", "A", "SA collection of the cell's points"),
    ParamSpec("t2sa_group", "HEXAPOD", "SA point group of the cell's points"),
    ParamSpec("target_map", "", "file naming other SA points for some targets ('<cell target> <SA point>' lines); "
              "'' = none"),
    ParamSpec("t2sa_read_timeout", 10.0, "a T2SA command waits this long for its reply", "s", 0.01, 3600.0),
    ParamSpec("t2sa_retries", 2, "re-measurements after ERR-305 (beam lost)", low=0, high=100),
    ParamSpec("t2sa_busy_timeout", 30.0, "a T2SA ERR-201 (busy) is waited out this long", "s", 0.01, 3600.0),
    ParamSpec("measure_timeout", 60.0, "a measurement request may take this long when the request gives none (t2sa, "
              "stream)", "s", 0.01, 86_400.0, "live"),
    ParamSpec("operator_timeout", 1800.0, "the operator source waits this long for a request's targets when the "
              "request gives no timeout", "s", 0.01, 86_400.0, "live"),
    ParamSpec("adapter_reconnect_timeout", 10.0, "the stream source waits this long for its adapter to reconnect "
              "after its connection dropped mid-step", "s", 0.0, 3600.0, "live"),
    ParamSpec("registration_repeats", 5, "shots per nest of a registration", low=1, high=1000, when="live"),
    ParamSpec("registration_retries", 2, "re-measurements of a nest that failed (a lost beam) during a registration "
              "by request", low=0, high=100, when="live"),
    ParamSpec("autostart", True, "configure and activate at start-up (lifecycle)", when="start"),
    ParamSpec("station_id", "S1", "station name"),
    ParamSpec("station_pose", (3.2, -1.6, 1.3, 2.7, 0.05, 0.4), "the simulated tracker in the base frame: x, y, z "
              "(m), phi, theta, sigma (rad)", "m, rad", length=6),
    ParamSpec("range_mpe_a", _t.range_mpe_a, "distance MPE, constant term", "m", 0.0, 0.01),
    ParamSpec("range_mpe_b", _t.range_mpe_b, "distance MPE, per metre", "m/m", 0.0, 0.001),
    ParamSpec("transverse_mpe_a", _t.transverse_mpe_a, "transverse MPE, constant term", "m", 0.0, 0.01),
    ParamSpec("transverse_mpe_b", _t.transverse_mpe_b, "transverse MPE, per metre", "m/m", 0.0, 0.001),
    ParamSpec("lost_beam_probability", 0.0, "of the simulated tracker losing the beam, per measurement", "", 0.0, 1.0),
    ParamSpec("registration_tolerance", 0.1e-3, "largest nest residual of a registration (a request may ask its "
              "own)", "m", 1e-9, 0.1, "live"),
    ParamSpec("stream_port", 0, "TCP port of the stream source (0 = any free port)", low=0, high=65535),
    ParamSpec("stream_max_line", 65536, "bytes: a stream line longer than this is refused (ERR) and discarded",
              low=64, high=1 << 24, when="live"),
    ParamSpec("seed", 1, "noise seed of the simulated tracker", low=0),
    ParamSpec("import_max_points", 500_000, "points: a file with more is refused whole (split it)", low=1,
              high=100_000_000, when="live"),
    ParamSpec("import_block", TRACKER_HISTORY_DEPTH // 2, "points published between waits for every reliable "
              f"subscriber's acknowledgement (at most the publisher's history, {TRACKER_HISTORY_DEPTH}; a wait takes "
              "from 10 ms to a few s: Fast DDS's heartbeat)", low=1, high=TRACKER_HISTORY_DEPTH, when="live"),
    ParamSpec("import_ack_timeout", 20.0, "the acknowledgements may come this much later than import_min_rate "
              "allows", "s", 0.0, 3600.0, "live"),
    ParamSpec("import_min_rate", 100.0, "points/s: a subscriber slower than this since the import started counts as "
              "stalled: the first N points sent must be acknowledged import_ack_timeout + N / import_min_rate s after "
              "the start, else the import stops, saying what was sent and what was acknowledged", "1/s", 1.0, 1e7,
              "live"),
    ParamSpec("continuous_targets", ("platform_reflector_1",), "targets measured in continuous mode (the three "
              "platform reflectors: a 6-DoF target)", when="live"),
    ParamSpec("continuous_rate", 100.0, "continuous-mode sample rate (at most the ground truth's rate)", "Hz", 0.1,
              1000.0, "live"),
    ParamSpec("clock_offset", 0.0, "the tracker's clock minus the cell's: added to the stamps of continuous samples",
              "s", -86_400.0, 86_400.0, "live"),
])

CALIBRATION_TABLE = ParamTable("calibration", [
    _frame_id(),
    ParamSpec("geometry_file", "", "the controller's model; '' = nominal", when="start"),
    ParamSpec("run_id", "", "campaign id in the events ('' = campaign-<UTC date-time>)", when="start"),
    ParamSpec("sweep_share", 1.0, "share of the furthest reachable sweep used, (0, 1]", "", 1e-6, 1.0, "live"),
    ParamSpec("validation_poses", 8, "poses of the accuracy check", low=1, high=1000, when="live"),
    ParamSpec("pose_test_cycles", 30, "cycles of the ISO 9283 pose test (30 in the standard)", low=1, high=1000,
              when="live"),
    ParamSpec("pose_test_alternate", False, "every second pose-test cycle the other way round (each pose approached "
              "from both sides: not the standard's cycle, RP then includes the lost motion; default off)", when="live"),
    ParamSpec("pose_test_direction_cycles", -1, "approaches of P1, P2, P4 from each of +x, +y, +z for vAP (ISO 9283 "
              "§7.3) after the cycles; -1: as many as pose_test_cycles, 0: no vAP", low=-1, high=100, when="live"),
    ParamSpec("pose_test_approach_distance", 0.02, "before the pose each vAP approach starts (a straight move along "
              "the direction)", "m", 1e-4, 0.5, "live"),
    ParamSpec("pose_test_repeats", STEP_REPEATS[POSE_TEST], "tracker shots averaged per reflector at each pose-test "
              "pose: ISO 9283 wants the measurement's uncertainty well below the repeatability it measures (50 shots: "
              "about 1.5 um at the TCP with the simulated tracker, against RP targets of 10 um; a tracker at 1 kHz "
              "takes them in 50 ms)", low=1, high=10_000, when="live"),
    ParamSpec("pose_test_stabilisation_window", 1.0, "the tracker keeps following each pose-test approach this long "
              "after the pose is reached, in continuous mode, for the stabilisation time and overshoot (0: off)", "s",
              0.0, 60.0, "live"),
    ParamSpec("test_cube_tilt", 0.0, "the ISO 9283 pose and path tests' orientation tilted by this from the work "
              "orientation (0: the paper's level work orientation; the cube is then the largest the guard passes "
              "there)", "rad", 0.0, math.pi / 2, "live"),
    ParamSpec("test_cube_azimuth", 0.0, "the azimuth of test_cube_tilt's axis", "rad", -2 * math.pi, 2 * math.pi,
              "live"),
    ParamSpec("path_test_paths", ("linear", "circle", "corner"), "paths of the ISO 9283 path test: linear, circle, "
              "corner", when="live"),
    ParamSpec("path_test_speeds", (1.0, 0.5, 0.1), "path test speeds, fractions of path_test_rated_speed (the "
              "standard's 100, 50, 10 %)", "", 1e-3, 1.0, "live"),
    ParamSpec("path_test_rated_speed", 0.15, "the rated TCP speed of the path test", "m/s", 1e-4, 1.0, "live"),
    ParamSpec("path_test_cycles", 10, "cycles of each path and speed (10 in the standard)", low=1, high=1000,
              when="live"),
    ParamSpec("path_test_preroll", 0.3, "of continuous tracking at rest before and after each traversal", "s", 0.0,
              10.0, "live"),
    ParamSpec("tracker_wait", 5.0, "a step waits this long for the tracker's services to appear before it fails, "
              "saying the tracker is offline", "s", 0.1, 3600.0, "live"),
    ParamSpec("repeats", 3, "tracker measurements averaged per target", low=1, high=10_000, when="live"),
    ParamSpec("design_time_budget", 900.0, "of tracker time (the time model) the designed_poses step's identification "
              "may take: as many poses as fit, chosen for the predicted position error (core.calibration.design)", "s",
              60.0, 36_000.0, "live"),
    ParamSpec("design_seed", 30, "seed of the designed campaign's candidate rays", low=0, when="live"),
    ParamSpec("design_region", DEFAULT_REGION, "where the designed campaign's criterion averages the predicted error: "
              "workspace (the whole workspace the guard passes), accuracy-check (the validation poses' region) or a "
              "CSV file of poses (x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg)", when="live"),
    ParamSpec("technician_time_per_pose", 45.0, "of the technician's work at a pose on a real cell (the time model of "
              "every design)", "s", 0.0, 3600.0, "live"),
    ParamSpec("tracker_shot_time", 1.0, "per tracker shot of one target (time model)", "s", 1e-4, 600.0, "live"),
    ParamSpec("retries", 2, "re-measurements after a lost beam", low=0, high=100, when="live"),
    ParamSpec("measure_timeout", 60.0, "one measurement request may take this long (the tracker's answer for every "
              "target of a pose; with an operator measuring by hand, minutes: the step fails after it, what was "
              "measured kept)", "s", 1.0, 86_400.0, "live"),
    ParamSpec("target_layout_file", "", "the cell's targets (config/targets.yaml's format); '' = the built-in "
              "layout. Recorded in the bag (register_station's summary)", when="start"),
    ParamSpec("drift_check", True, "measure the base nests again at the end of each step that moves: a step whose "
              "nests moved more than registration_tolerance since the registration is flagged (its data kept and "
              "marked)", when="live"),
    ParamSpec("registration_tolerance", 0.1e-3, "the largest nest drift a step's drift check accepts (as the "
              "ingester's registration)", "m", 1e-9, 0.1, "live"),
    ParamSpec("settle_time", 0.3, "after a move before measuring", "s", 0.0, 60.0, "live"),
    ParamSpec("move_timeout", 120.0, "per move", "s", 1.0, 3600.0, "live"),
    ParamSpec("max_linear_velocity", 0.15, "of the campaign moves", "m/s", 1e-4, 1.0, "live"),
    ParamSpec("max_angular_velocity", 0.3, "of the campaign moves", "rad/s", 1e-4, 2.0, "live"),
    ParamSpec("move_path_tolerance", 0.002, "leg tracking error that aborts a campaign move (measurements are taken "
              "at rest)", "m", 1e-6, 0.1, "live"),
    ParamSpec("guard_node", "workspace_guard", "the workspace_guard whose limits the steps plan their poses with (its "
              "parameters are read at the start of every step that moves: the guard owns the limits)", when="start"),
])
