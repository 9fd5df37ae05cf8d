"""The simulated joint driver: the drive state machine (core.controller.drive) over the simulated actuator bank of
the as-built cell (core.sim.actuator), as ros2_control's mock_components/GenericSystem is the mock backend of its
SystemInterface."""

from __future__ import annotations

import numpy as np

from hexapod_ros.core.controller.drive import DriverParams, DriveState, DriveStateMachine, with_consequence
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams
from hexapod_ros.core.types import FloatArray

__all__ = ["DriveState", "DriverParams", "SimulatedDriver", "simulated_bank", "with_consequence"]


def simulated_bank(cell: AsBuiltCell, actuator: ActuatorParams, start: FloatArray, dt: float, seed: int
                   ) -> ActuatorBank:
    """The as-built cell's six simulated actuators at commanded lengths `start` (6,) m, servo period `dt` s: every
    error source of the cell (actuator errors, hard stops, lost motion, settling)."""
    return ActuatorBank(actuator, cell.actuator_errors, cell.hard_stop_min, cell.hard_stop_max,
                        cell.actuator_errors.real_from_commanded(start), dt, np.random.default_rng(seed),
                        cell.lost_motion, None if cell.settling is None else cell.settling.kernel_rows)


class SimulatedDriver(DriveStateMachine):
    """The drive state machine over the simulated actuators of `cell` (at mid-stroke, or `initial_lengths` (6,) m)."""

    def __init__(self, cell: AsBuiltCell, params: DriverParams | None = None,
                 actuator: ActuatorParams | None = None, initial_lengths: FloatArray | None = None,
                 seed: int = 0) -> None:
        params = params or DriverParams()
        start = (np.asarray(cell.nominal.stroke_mid, dtype=np.float64) if initial_lengths is None
                 else np.asarray(initial_lengths, dtype=np.float64))
        super().__init__(cell, params, simulated_bank(cell, actuator or ActuatorParams(), start,
                                                      1.0 / params.servo_rate, seed))
        self.bank: ActuatorBank = self.bank  # the simulated actuators (their gains, integrator, hard stops)
