"""joint_driver_sim: the simulated cell's six actuators (a lifecycle node).

Simulates the as-built machine (config/as_built_sim.yaml): displaced joint centres, actuator
length errors, a 2.5 t platform, motor + screw dynamics, encoder quantisation and noise, hard
stops, under a servo loop on its own thread at `servo_rate` (1 kHz by default, never below 500 Hz).

Lifecycle: unconfigured -> configure (reads parameters, builds the cell) -> inactive -> activate
(starts the servo thread, drives DISABLED) -> active. `autostart: true` does both at start-up.
Deactivate stops the legs (controlled) and halts the servo thread.

Topics and services: the drivers' contract (nodes.joint_driver_node); joint states carry the motor forces (N)
at `joint_state_rate`, the cell temperature is the as-built thermal profile's (without one 20 deg C).
Parameters: nodes.driver_tables.SIM_TABLE (`joint_driver_sim --help` lists them).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy.utilities

from hexapod_ros.core.controller.drive import DriverParams, DriveStateMachine
from hexapod_ros.core.controller.simulated import SimulatedDriver
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.sim.actuator import ActuatorParams
from hexapod_ros.core.stamps import split_seconds
from hexapod_ros.nodes.common import autostart, run_node
from hexapod_ros.nodes.driver_tables import LIVE_ACTUATOR_PARAMS, LIVE_DRIVER_PARAMS, SIM_TABLE
from hexapod_ros.nodes.joint_driver_node import JointDriverNode
from hexapod_ros.nodes.parameters import print_help_and_exit

# periods simulated at once after a stalled tick: 1 s of machine time (about 60 ms of CPU). The
# machine does not pause while the simulator's process is descheduled; a 118 ms stall seen on a
# loaded 2-core machine, cut to 100 periods, made the plant jump and the planner abort at 8.6 mm.
# Only a longer stall makes time jump.
MAX_CATCH_UP = 1000
#: the simulated actuators' parameters (ActuatorParams fields) the table sets
ACTUATOR_FIELDS = ("moving_mass", "encoder_resolution", "encoder_noise", *LIVE_ACTUATOR_PARAMS)


class JointDriverSim(JointDriverNode):
    """The drivers' shell over the drive state machine on the simulated actuators of the as-built cell."""

    HARDWARE_ID = "simulated as-built cell"
    _max_rate_text = "servo_rate"

    def __init__(self) -> None:
        super().__init__("joint_driver_sim", SIM_TABLE)
        if self._unknown_params:
            self.get_logger().warn(f"not parameters of joint_driver_sim (ignored): {', '.join(self._unknown_params)}")
        self._sim_periods = 0

    def _max_rate(self, values: dict[str, Any]) -> float:
        return float(values["servo_rate"])

    def _configure(self, values: dict[str, Any], cell: AsBuiltCell, path: str) -> tuple[DriveStateMachine, str]:
        dparams = DriverParams(servo_rate=values["servo_rate"], **{n: values[n] for n in LIVE_DRIVER_PARAMS})
        aparams = replace(ActuatorParams(), **{n: values[f"actuator.{n}"] for n in ACTUATOR_FIELDS})
        init = np.asarray(values["initial_lengths"], dtype=np.float64)
        start = None if np.all(init == 0) else init
        if start is not None and (np.any(start < cell.nominal.stroke_min) or np.any(start > cell.nominal.stroke_max)):
            raise ConfigurationError(f"initial_lengths {start.tolist()} m outside the stroke "
                                     f"[{cell.nominal.stroke_min.min():.4f}, {cell.nominal.stroke_max.max():.4f}] m")
        if values["idle_batch_period"] < values["batch_period"]:
            raise ConfigurationError(f"idle_batch_period must be at least batch_period ({values['batch_period']:g} s), "
                                     f"got {values['idle_batch_period']}")
        driver = SimulatedDriver(cell, dparams, aparams, start, seed=int(values["seed"]))
        return driver, f"as-built cell '{cell.true.name}' ({path}), servo {dparams.servo_rate:.0f} Hz"

    def _gains_of(self, changes: dict[str, Any], drv: DriveStateMachine) -> object | None:
        """The simulated drives' gains with the live `actuator.*` changes."""
        achanges: dict[str, Any] = {n.removeprefix("actuator."): float(v) for n, v in changes.items()
                                    if n.startswith("actuator.")}
        if not achanges:
            return None
        assert isinstance(drv, SimulatedDriver)
        return replace(drv.bank.p, **achanges)

    # ---------------------------------------------------------------- servo thread
    def _servo_loop(self) -> None:
        """The simulated servo in batches: the thread wakes every `batch_period` (10-20 ms) on absolute
        deadlines and steps every servo period of simulated time that has become due since the last
        wake-up (10-20 at 1 kHz), each with the desired state of its own instant: the same physics as one
        period per wake-up, without a 1 kHz wall-clock thread. The simulated clock stays locked to the
        node clock: a late wake-up steps more periods, so OS jitter shows in the wake-up statistics
        (servo_period_jitter_*), not as a tracking error. Joint states are the encoder samples of every
        `servo_rate / joint_state_rate`-th period, stamped with that period's simulated time. The
        driver state and the ground truth go out from the same wake-up when they are due."""
        assert self._driver is not None
        self._set_realtime_priority()
        dt = self._driver.dt
        batch = max(float(self._param("batch_period")), dt)  # the table bounds it to [1, 50] ms
        idle_batch = max(float(self._param("idle_batch_period")), batch)
        now_s = self._wall_clock()
        state_period = 1.0 / float(self._param("state_rate"))
        start = time.perf_counter()
        deadline = start
        last = start
        t_sim = now_s()  # time of the last simulated period
        next_state = next_truth = t_sim
        resting = False
        while self._running.is_set():
            planned = idle_batch if resting else batch
            deadline += planned
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # fell far behind: resynchronise the deadlines instead of bursting
                deadline = time.perf_counter()
            tick = time.perf_counter()
            t_now = now_s()
            steps = int((t_now - t_sim) / dt)  # whole periods of simulated time due (batch / dt, usually 10)
            if steps > MAX_CATCH_UP:  # a stall longer than the catch-up window: time jumps
                t_sim, steps = t_now - dt, 1
            samples = []
            with self._lock:
                drv = self._driver
                if drv is None:
                    break
                if steps > 0:
                    # the plant and the desired state share the simulated clock: one time per period
                    times = t_sim + dt * np.arange(1, steps + 1, dtype=np.float64)
                    meas, vel, force = drv.step_many(times)
                    first = self._sim_periods + 1
                    for j in range(-first % self._js_every, steps, self._js_every):  # periods with an encoder sample
                        samples.append((float(times[j]), meas[j], vel[j], force[j]))
                    t_sim = float(times[-1])
                    self._sim_periods += steps
                resting = self._resting(drv)
            self._periods.append((tick - last, steps, planned))
            last = tick
            for t_s, pos, vel, force in samples:
                try:  # stamped with the encoder sample's (simulated) time
                    self._js_pub.publish(self._js_message(*split_seconds(t_s), pos, vel, force))
                except Exception:  # the context is shutting down (Ctrl-C): end the loop quietly
                    if not rclpy.utilities.ok():
                        return
                    raise
            try:
                if t_now >= next_state:
                    next_state = max(next_state + state_period, t_now - state_period)
                    self._state_timer()
                if t_now >= next_truth:
                    next_truth = max(next_truth + self._truth_period, t_now - self._truth_period)
                    self._publish_truth(t_sim)
            except Exception:
                if not rclpy.utilities.ok():
                    return
                raise

    def servo_statistics(self) -> tuple[float, float, float]:
        """(simulated servo rate Hz, p99 |wake-up period - batch period| s, max) over the last window:
        the rate counts simulated servo periods per second of wall time (servo_rate when the simulation
        keeps up); the jitter is that of the simulation thread's wake-ups."""
        per = np.array(self._periods)
        if per.shape[0] < 10 or self._driver is None:
            return 0.0, 0.0, 0.0
        dev = np.abs(per[:, 0] - per[:, 2])  # each wake-up against its own planned interval (batch or idle batch)
        return float(per[:, 1].sum() / per[:, 0].sum()), float(np.percentile(dev, 99)), float(dev.max())


def main(args: list[str] | None = None) -> int:
    import sys

    # The simulation thread shares the GIL with the executor thread. It steps whole batches of servo
    # periods and catches up on a late wake-up, so Python's default switch interval (5 ms) costs at
    # most a late batch, never a tracking error; a shorter interval only costs CPU in thread switches.
    sys.setswitchinterval(0.002)
    print_help_and_exit(SIM_TABLE, args)
    return run_node(lambda: autostart(JointDriverSim()), "joint_driver_sim", args)


if __name__ == "__main__":
    raise SystemExit(main())
