"""The model a controller works with: a geometry file loaded once, with its kinematics, its actuator
corrections and thermal compensation (core.model.calibrated_model), and the cell temperature it scales by.

`load_cell_model` is the one loader of a geometry file for the nodes and the CLI; `CellModel` is the one
wrapper. Any geometry file loads (an uncalibrated one has identity corrections).

The kinematics work in real lengths (joint centre to joint centre); on every ROS interface leg lengths
are the actuators' own (what the drives take and the encoders report): `command` and `real` convert.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hexapod_ros.core.errors import GeometryError, HexapodError
from hexapod_ros.core.model.calibrated_model import CalibratedModel, load_calibrated
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.types import FloatArray


@dataclass
class CellTemperature:
    """The newest reading of the cell's temperature, deg C (None: none yet), shared by a node's models."""

    value: float | None = None


@dataclass(frozen=True)
class CellModel:
    """A loaded geometry file: its calibrated model, its kinematics, the file, and the temperature reading
    its thermal compensation scales by (until the first reading: the lengths as calibrated)."""

    calibrated: CalibratedModel
    path: Path  # resolved
    kin: Kinematics
    temperature: CellTemperature = field(default_factory=CellTemperature)

    def command(self, real: FloatArray) -> FloatArray:
        """Actuator lengths (..., 6) m for real lengths (at the cell's temperature, when compensated)."""
        return self.calibrated.command_at(real, self.temperature.value)

    def real(self, command: FloatArray) -> FloatArray:
        """Real lengths (..., 6) m of actuator lengths (at the cell's temperature, when compensated)."""
        return self.calibrated.real_at(command, self.temperature.value)

    @property
    def is_calibrated(self) -> bool:
        """The file carries actuator corrections (a calibrated model), not only a geometry."""
        return not self.calibrated.actuators.is_identity


def load_cell_model(path: str | Path, temperature: CellTemperature | None = None) -> CellModel:
    """Load a geometry file (the shell resolves '' to the nominal file: hexapod_ros.resources.geometry_path);
    GeometryError naming the file on refusal."""
    p = Path(path)
    cal = load_calibrated(p)
    try:
        kin = Kinematics(cal.geometry)
    except HexapodError as exc:
        raise GeometryError(f"geometry file '{p}': {exc}") from None
    return CellModel(cal, p.resolve(), kin, temperature if temperature is not None else CellTemperature())
