"""The cell's topic, service and action names: each written once, here (docs/nodes.md lists them by node).

Names are relative, so a node or client started in a namespace (`hexapod cell --namespace cell_a`)
resolves them under it (`/cell_a/hexapod/joint_states`). Code that matches names in a recorded bag,
where every name is absolute, uses `absolute()`.

The tests write the names out in full on purpose: they are the contract's independent statement,
and a rename here that they did not expect fails them.
"""

from __future__ import annotations

from hexapod_ros.core.errors import RequestError

# -- the kinematics server -------------------------------------------------------------------------
KINEMATICS = "hexapod/kinematics"
SOLVE_IK = f"{KINEMATICS}/solve_ik"
SOLVE_FK = f"{KINEMATICS}/solve_fk"
KINEMATICS_LOAD_GEOMETRY = f"{KINEMATICS}/load_geometry"
JOINT_STATES = "hexapod/joint_states"  # sensor_msgs/JointState: the six leg lengths, m
PLATFORM_POSE = "hexapod/platform_pose"  # geometry_msgs/PoseStamped: their forward kinematics
MARKERS = "hexapod/markers"

# -- the workspace guard ---------------------------------------------------------------------------
GUARD = "hexapod/guard"
SAFETY_STATE = f"{GUARD}/safety_state"
ENVELOPE_MARKERS = f"{GUARD}/envelope_markers"
CHECK_POSE = f"{GUARD}/check_pose"
CHECK_TRAJECTORY = f"{GUARD}/check_trajectory"
FURTHEST_REACHABLE = f"{GUARD}/furthest_reachable"
GUARD_LOAD_GEOMETRY = f"{GUARD}/load_geometry"
GUARD_RESET = f"{GUARD}/reset"
GUARD_STOP = f"{GUARD}/stop"

# -- the trajectory planner ------------------------------------------------------------------------
PLANNER = "hexapod/planner"
SETPOINT = f"{PLANNER}/setpoint"  # geometry_msgs/PoseStamped: one pose for the guard
POSE_TRAJECTORY = f"{PLANNER}/trajectory"  # PoseTrajectorySegment: the planned path for the guard
EXECUTE_PATH = f"{PLANNER}/execute_path"  # the ExecutePath action
SET_FRAMES = f"{PLANNER}/set_frames"
PLANNER_LOAD_GEOMETRY = f"{PLANNER}/load_geometry"

# -- the joint driver ------------------------------------------------------------------------------
DRIVER = "hexapod/driver"
DRIVER_STATE = f"{DRIVER}/state"
LEG_COMMAND = f"{DRIVER}/command"  # LegSetpoint: only the guard publishes it
LEG_TRAJECTORY = f"{DRIVER}/trajectory"  # LegTrajectorySegment: only the guard publishes it
DRIVER_SERVICES = ("enable", "disable", "stop", "home")  # std_srvs/Trigger each
DRIVER_ENABLE = f"{DRIVER}/enable"
GROUND_TRUTH = "hexapod/sim/ground_truth"  # the simulated cell's true pose: for the simulated tracker only

# -- metrology and calibration ---------------------------------------------------------------------
TRACKER_MEASUREMENTS = "tracker/measurements"
TRACKER_MEASURE = "tracker/measure"
TRACKER_REGISTER_STATION = "tracker/register_station"
TRACKER_SET_STATION = "tracker/set_station"
TRACKER_CONTINUOUS = "tracker/continuous"
TRACKER_IMPORT_FILE = "tracker/import_file"
TRACKER_OPERATOR_ACTION = "tracker/operator_action"  # the operator source: skip, again, abort, paste
TRACKER_OPERATOR_PROMPT = "tracker/operator_prompt"  # std_msgs/String JSON, latched: what the operator is asked
CALIBRATION = "hexapod/calibration"
CALIBRATION_EVENTS = f"{CALIBRATION}/events"
CELL_TEMPERATURE = "hexapod/cell_temperature"  # sensor_msgs/Temperature, deg C (the message's unit)
DIAGNOSTICS = "/diagnostics"


def driver_service(name: str) -> str:
    """The joint driver's Trigger service `name` (one of DRIVER_SERVICES)."""
    if name not in DRIVER_SERVICES:
        raise RequestError(f"driver service {name!r} is not one of {DRIVER_SERVICES}")
    return f"{DRIVER}/{name}"


def calibration_service(step: str) -> str:
    """The calibration node's Trigger service for one step (core.calibration.data.ALL_STEPS)."""
    return f"{CALIBRATION}/{step}"


def action_status(action: str) -> str:
    """The hidden status topic of an action (rcl's naming)."""
    return f"{action}/_action/status"


def action_cancel(action: str) -> str:
    """The hidden cancel service of an action (rcl's naming)."""
    return f"{action}/_action/cancel_goal"


def absolute(name: str) -> str:
    """The name as it appears in a bag recorded in the root namespace."""
    return name if name.startswith("/") else f"/{name}"
