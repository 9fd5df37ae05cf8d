"""The two joint drivers' parameters, one table each (core.parameters): joint_driver_sim's (the simulated drives and
the machine) and joint_driver_linuxcnc's (the stream to LinuxCNC). They share the drive state machine's limits and
the topics; neither takes the other's own. No rclpy here (docs and `--help` read them)."""

from __future__ import annotations

from hexapod_ros import names
from hexapod_ros.core.controller.drive import DriverParams, DriveStateMachine
from hexapod_ros.core.parameters import ParamSpec, ParamTable
from hexapod_ros.core.sim.actuator import ActuatorParams
from hexapod_ros.nodes.common import BASE_FRAME_ID

_dp, _ap = DriverParams(), ActuatorParams()

#: the drive state machine's limits settable at run time, at rest ("access to controller gains", as the paper's
#: retrofit asked): refused while the legs move or a trajectory executes
LIVE_DRIVER_PARAMS = DriveStateMachine.LIVE_PARAMS
#: the simulated drives' gains and limits settable at run time, at rest (names without the `actuator.` prefix)
LIVE_ACTUATOR_PARAMS = ("position_gain", "velocity_bandwidth", "integral_corner", "max_force", "max_velocity")


def _head(as_built_text: str) -> list[ParamSpec]:
    return [
        ParamSpec("base_frame_id", BASE_FRAME_ID, "frame_id of the base frame in this node's messages", when="start"),
        ParamSpec("as_built_file", "", as_built_text),
        ParamSpec("autostart", True, "configure and activate at start-up (lifecycle)", when="start"),
        ParamSpec("enable_on_activate", False, "enable the drives when activated"),
    ]


def _state_machine(rate_high_text: str, joint_state_rate: float) -> list[ParamSpec]:
    d = _dp
    return [
        ParamSpec("joint_state_rate", joint_state_rate, f"/{names.JOINT_STATES} rate ({rate_high_text})", "Hz", 1.0, 10_000.0),
        ParamSpec("ground_truth_rate", 100.0, f"/{names.GROUND_TRUTH} rate ({rate_high_text})", "Hz", 1.0, 10_000.0),
        ParamSpec("watchdog_timeout", d.watchdog_timeout, "without a valid setpoint while moving -> stop + FAULT", "s",
                  0.01, 2.0, "live"),
        ParamSpec("extrapolation_limit", d.extrapolation_limit, "a late stream is extrapolated for this long, then the "
                  "driver decelerates (below watchdog_timeout)", "s", 0.001, 1.0, "live"),
        ParamSpec("max_setpoint_jump", d.max_setpoint_jump, "a jog setpoint further than this from the stream carried "
                  "on to its stamp is refused (FAULT)", "m", 1e-5, 0.05, "live"),
        ParamSpec("stop_deceleration", d.stop_deceleration, "per leg, controlled stop", "m/s^2", 0.1, 20.0, "live"),
        ParamSpec("stop_jerk", d.stop_jerk, "per leg, controlled stop", "m/s^3", 1.0, 1000.0, "live"),
        ParamSpec("home_velocity", d.home_velocity, "per leg, homing", "m/s", 0.001, 0.5, "live"),
        ParamSpec("home_acceleration", d.home_acceleration, "per leg, homing", "m/s^2", 0.01, 5.0, "live"),
        ParamSpec("home_jerk", d.home_jerk, "per leg, homing", "m/s^3", 0.1, 100.0, "live"),
        ParamSpec("seed", 0, "random seed of the simulated encoder noise", low=0),
        ParamSpec("realtime_priority", 0, "SCHED_FIFO priority of the servo (bridge) thread; 0 = normal scheduling",
                  low=0, high=99),
        ParamSpec("state_rate", 20.0, f"/{names.DRIVER_STATE} while moving", "Hz", 1.0, 1000.0),
        ParamSpec("idle_state_rate", 5.0, f"/{names.DRIVER_STATE} at rest (and on every change)", "Hz", 0.1, 1000.0),
    ]


def _tail() -> list[ParamSpec]:
    return [
        ParamSpec("seal_key_file", "", "the cell's secret (mode 0600) the guard seals commands with; '' = "
                  "$ROS_HOME/hexapod_ros/cell_seal[_<namespace>].key, drawn when absent", when="start"),
        ParamSpec("command_topic", names.LEG_COMMAND, "the jog stream in (LegSetpoint, sealed)", when="start"),
        ParamSpec("trajectory_topic", names.LEG_TRAJECTORY, "trajectory segments in (LegTrajectorySegment, sealed)",
                  when="start"),
        ParamSpec("joint_state_topic", names.JOINT_STATES, "joint states out", when="start"),
    ]


SIM_TABLE = ParamTable("joint_driver_sim", [
    *_head("as-built cell YAML; '' = config/as_built_sim.yaml"),
    ParamSpec("servo_rate", _dp.servo_rate, "servo loop rate of the simulated drives (never below 500 Hz)", "Hz",
              500.0, 10_000.0),
    *_state_machine("at most servo_rate", 500.0),
    ParamSpec("initial_lengths", (0.0,) * 6, "leg lengths at start-up, controller units; zeros = mid-stroke", "m",
              low=0.0, length=6),
    ParamSpec("actuator.moving_mass", _ap.moving_mass, "per leg: rod, nut and the leg's share of the platform", "kg",
              1.0, 10_000.0),
    ParamSpec("actuator.encoder_resolution", _ap.encoder_resolution, "per count", "m", 1e-9, 1e-3),
    ParamSpec("actuator.encoder_noise", _ap.encoder_noise, "1 sigma", "m", 0.0, 1e-3),
    ParamSpec("actuator.position_gain", _ap.position_gain, "position loop Kp", "1/s", 1.0, 1000.0, "live"),
    ParamSpec("actuator.velocity_bandwidth", _ap.velocity_bandwidth, "velocity loop (Kv = m 2 pi f)", "Hz", 1.0, 500.0,
              "live"),
    ParamSpec("actuator.integral_corner", _ap.integral_corner, "velocity loop integral corner (Ki = Kv 2 pi f); 0 = "
              "none", "Hz", 0.0, 50.0, "live"),
    ParamSpec("actuator.max_force", _ap.max_force, "drive current limit through the screw", "N", 100.0, 50_000.0,
              "live"),
    ParamSpec("actuator.max_velocity", _ap.max_velocity, "drive velocity limit", "m/s", 0.001, 1.0, "live"),
    ParamSpec("batch_period", 0.01, "simulated servo periods stepped at once by the simulation thread (the servo and "
              "plant still run at servo_rate in simulated time)", "s", 0.001, 0.05),
    ParamSpec("idle_batch_period", 0.04, "between the simulation thread's wake-ups while nothing moves, no motion is "
              "queued and no jog stream runs (>= batch_period): each wake-up costs more CPU than its work, at rest "
              "most of the idle cell's", "s", 0.001, 0.05),
    *_tail(),
])

LINUXCNC_TABLE = ParamTable("joint_driver_linuxcnc", [
    *_head("the machine behind LinuxCNC's simulated drives (as-built cell YAML); '' = config/as_built_sim.yaml"),
    *_state_machine("at most 1 / bridge_period", 100.0),
    ParamSpec("stream_lead", 0.1, "samples handed to LinuxCNC ahead of time: covers the bridge's stalls; a stop of "
              "this driver takes effect after them", "s", 0.02, 1.0, "start"),
    ParamSpec("bridge_period", 0.005, "between the bridge's wake-ups (it refills the stream, reads the feedback); at "
              "most stream_lead / 4", "s", 0.001, 0.25, "start"),
    ParamSpec("rest_bridge_period", 0.04, "between the bridge's wake-ups while the legs are at rest, nothing is queued "
              "and no jog or stop runs (bridge_period..stream_lead / 2): a command waits at most this for its first "
              "samples, which still go stream_lead ahead", "s", 0.001, 0.5, "start"),
    ParamSpec("linuxcnc_timeout", 10.0, "LinuxCNC may take this long to switch on and home", "s", 0.5, 120.0,
              "start"),
    *_tail(),
])

#: joint_driver_sim's own parameters (its simulated drives'), refused by name when given to joint_driver_linuxcnc
SIMULATOR_ONLY_PARAMS = frozenset(SIM_TABLE.names) - frozenset(LINUXCNC_TABLE.names)
