"""The driver's state machine over a real controller: the stand-in for the simulated actuator bank.

joint_driver_linuxcnc runs the same drive state machine as the simulated driver (core.controller.drive: the
trajectory queue and its checks, stops along the path, homing, the jog stream, the watchdog), a stream lead
ahead of the controller. Where the simulated driver steps its actuators, this follower records each servo
period's desired leg state, which the node streams to the controller, one sample per period; the legs'
feedback, tracking error and faults come from the controller. `measured` is the position last streamed:
where the controller will have the legs once it has executed the stream.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.types import FloatArray


class CommandFollower:
    """Records the desired positions (n, 6) m of the periods the state machine runs; `take()` hands them on."""

    def __init__(self, start: FloatArray, machine: Any = None) -> None:
        """`machine`: the simulated machine behind a simulated controller's drives (an ActuatorBank stepped on
        the controller's drive commands), whose rods carry the platform; None: a real machine."""
        self.machine = machine
        self.measured = np.asarray(start, dtype=np.float64).copy()
        self.measured_velocity = np.zeros(6)
        self.v = np.zeros(6)
        self.force = np.zeros(6)  # the controller reports no force
        self.at_hard_stop = np.zeros(6, dtype=bool)  # the controller's limit switches report these
        self._out: list[FloatArray] = []
        self._out_v: list[FloatArray] = []

    @property
    def rod(self) -> FloatArray:
        """The rods' real lengths (6,) m: the simulated machine's, else the position streamed."""
        return self.machine.rod if self.machine is not None else self.measured

    def release_brakes(self, load: FloatArray) -> None:
        """The controller's servo and brakes are its own (the node switches its machine on)."""

    def set_gains(self, params: object) -> None:
        raise RequestError("the drive gains are the controller's (LinuxCNC's INI and HAL), not the driver's")

    def place(self, position: FloatArray) -> None:
        """The legs are at `position` (6,) m (the controller's feedback, e.g. after it stopped them itself)."""
        self.measured = np.asarray(position, dtype=np.float64).copy()
        self.v = np.zeros(6)
        self.measured_velocity = np.zeros(6)

    def step(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool) -> None:
        if servo_on:
            self.measured = np.asarray(x_d, dtype=np.float64).copy()
            self.v = np.asarray(v_d, dtype=np.float64).copy()
        else:
            self.v = np.zeros(6)
        self.measured_velocity = self.v
        self._out.append(self.measured.copy()[None])
        self._out_v.append(self.v.copy()[None])

    def steps(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool
              ) -> tuple[int, FloatArray, FloatArray, FloatArray, FloatArray]:
        n = x_d.shape[0]
        if servo_on:
            pos, vel = np.array(x_d, dtype=np.float64), np.array(v_d, dtype=np.float64)
        else:
            pos, vel = np.broadcast_to(self.measured, (n, 6)).copy(), np.zeros((n, 6))
        self.measured, self.v = pos[-1].copy(), vel[-1].copy()
        self.measured_velocity = self.v
        self._out.append(pos)
        self._out_v.append(vel)
        return n, np.zeros(n), pos, vel, np.zeros((n, 6))

    def take(self) -> tuple[FloatArray, FloatArray]:
        """The desired positions (n, 6) m and velocities (n, 6) m/s recorded since the last call, in period
        order."""
        x = np.concatenate(self._out) if self._out else np.empty((0, 6))
        v = np.concatenate(self._out_v) if self._out_v else np.empty((0, 6))
        self._out, self._out_v = [], []
        return x, v
