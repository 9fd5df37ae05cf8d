"""A calibrated hexapod model: geometry in the paper's frames, actuator corrections, metrology
frames, provenance. Saved in the geometry file format plus three sections, so that every loader of
a geometry file reads it, and the calibration-aware ones apply the corrections.

  actuator_corrections:  real length = offset + (1 + gain) * commanded length, per leg
                         (offset in the file's length unit, gain dimensionless); the controller
                         commands (real - offset) / (1 + gain) to get the real length it wants
  metrology:             base_frame: the nest (tracker registration) frame -> calibrated base frame;
                         reflectors: the platform reflectors in the calibrated platform frame
  thermal_compensation:  (optional) the temperature at which the lengths hold and the legs' expansion:
                         the controller scales them by the measured cell temperature
  calibration:           method, bag, date, figures
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hexapod_ros.core.config_file import parse_guarded, read_yaml_file
from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.as_built import expansion_problem
from hexapod_ros.core.model.geometry import LEG_NAMES, LENGTH_UNITS, HexapodGeometry, geometry_from_dict
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.types import FloatArray


@dataclass(frozen=True)
class ActuatorCorrection:
    """real = offset + (1 + gain) * commanded, per leg (offset m, gain dimensionless)."""

    offset: FloatArray  # (6,) m
    gain: FloatArray  # (6,)

    @staticmethod
    def none() -> ActuatorCorrection:
        return ActuatorCorrection(np.zeros(6), np.zeros(6))

    def real(self, commanded: FloatArray) -> FloatArray:
        """Real lengths (..., 6) of commanded ones."""
        return np.asarray(self.offset + (1.0 + self.gain) * np.asarray(commanded))

    def command(self, real: FloatArray) -> FloatArray:
        """Commanded lengths (..., 6) that give the real ones."""
        return np.asarray((np.asarray(real) - self.offset) / (1.0 + self.gain))

    @cached_property
    def is_identity(self) -> bool:  # asked at every conversion (the console: each snapshot)
        return bool(np.all(self.offset == 0) and np.all(self.gain == 0))


#: the reference temperature of dimensional metrology (ISO 1), deg C: a temperature-compensated model's
#: lengths hold there
REFERENCE_TEMPERATURE_C = 20.0


@dataclass(frozen=True)
class ThermalCompensation:
    """A temperature-compensated model: its leg lengths hold at `reference_c`; at a cell temperature T
    every real leg is (offset + (1 + gain) * commanded) * (1 + expansion * (T - reference_c)), so the
    controller divides the real length it wants by that factor before the actuator correction."""

    expansion: float  # 1/K (steel 11.7e-6)
    reference_c: float = REFERENCE_TEMPERATURE_C

    def factor(self, temperature_c: float | FloatArray) -> FloatArray:
        """1 + expansion (T - reference): the legs' length at T over theirs at the reference."""
        return np.asarray(1.0 + self.expansion * (np.asarray(temperature_c, dtype=np.float64) - self.reference_c))

    def to_dict(self) -> dict[str, Any]:
        return {"model": "real = (offset + (1 + gain) * commanded) * (1 + expansion_per_kelvin * (T - reference_c))",
                "expansion_per_kelvin": float(self.expansion), "reference_c": float(self.reference_c)}


def thermal_from_dict(data: Any) -> ThermalCompensation | None:
    """Parse a `thermal_compensation` section (absent: None); GeometryError naming the field."""
    if data is None:
        return None
    if not isinstance(data, dict) or not {"expansion_per_kelvin", "reference_c"} <= set(data) \
            or set(data) - {"expansion_per_kelvin", "reference_c", "model"}:
        raise GeometryError(f"thermal_compensation: expected a mapping with expansion_per_kelvin and reference_c, got "
                            f"{data!r}")
    exp = _number(data["expansion_per_kelvin"], "thermal_compensation.expansion_per_kelvin")
    ref = _number(data["reference_c"], "thermal_compensation.reference_c")
    if problem := expansion_problem(exp, "thermal_compensation.expansion_per_kelvin"):
        raise GeometryError(problem)
    if not (np.isfinite(ref) and -50.0 <= ref <= 100.0):
        raise GeometryError(f"thermal_compensation.reference_c must be in [-50, 100] deg C, got {ref}")
    return ThermalCompensation(exp, ref)


@dataclass
class CalibratedModel:
    geometry: HexapodGeometry  # A_i in the calibrated base frame, B_i in the calibrated platform frame
    actuators: ActuatorCorrection
    base_frame: Rigid  # nest frame -> calibrated base frame
    reflectors: FloatArray  # (J, 3) m, calibrated platform frame
    info: dict[str, Any] = field(default_factory=dict)
    thermal: ThermalCompensation | None = None  # None: lengths that hold at whatever temperature it was made

    def command_at(self, real: FloatArray, temperature_c: float | FloatArray | None = None) -> FloatArray:
        """Actuator lengths (..., 6) that give the real ones at the cell temperature (deg C, per pose (...)
        or one; None or no compensation: as calibrated)."""
        return command_at(self.actuators, self.thermal, real, temperature_c)

    def real_at(self, commanded: FloatArray, temperature_c: float | FloatArray | None = None) -> FloatArray:
        """Real lengths (..., 6) of actuator lengths at the cell temperature (see command_at)."""
        return real_at(self.actuators, self.thermal, commanded, temperature_c)


    def to_dict(self, unit: str = "mm") -> dict[str, Any]:
        s = 1.0 / LENGTH_UNITS[unit]
        d = self.geometry.to_dict(unit)
        d["actuator_corrections"] = {
            "model": "real = offset + (1 + gain) * commanded",
            "offset": {n: round(float(v) * s, 6) for n, v in zip(LEG_NAMES, self.actuators.offset, strict=True)},
            "gain": {n: float(v) for n, v in zip(LEG_NAMES, self.actuators.gain, strict=True)},
        }
        d["metrology"] = {"base_frame": {"from": "tracker nest frame", **self.base_frame.to_dict()},
                          "reflectors_mm": (self.reflectors * 1e3).tolist()}
        if self.thermal is not None:
            d["thermal_compensation"] = self.thermal.to_dict()
        d["calibration"] = self.info
        return d


def command_at(actuators: ActuatorCorrection, thermal: ThermalCompensation | None, real: FloatArray,
               temperature_c: float | FloatArray | None) -> FloatArray:
    """Actuator lengths (..., 6) for real lengths at the cell temperature: the real lengths referred to
    the compensation's reference temperature, then the actuator correction (None: no compensation)."""
    if thermal is None or temperature_c is None:  # an uncalibrated model's lengths pass as they are
        return np.asarray(real) if actuators.is_identity else actuators.command(real)
    return actuators.command(np.asarray(real) / thermal.factor(temperature_c)[..., None])


def real_at(actuators: ActuatorCorrection, thermal: ThermalCompensation | None, commanded: FloatArray,
            temperature_c: float | FloatArray | None) -> FloatArray:
    """Real lengths (..., 6) of actuator lengths at the cell temperature (command_at's inverse)."""
    if thermal is None or temperature_c is None:
        return np.asarray(commanded) if actuators.is_identity else actuators.real(commanded)
    return np.asarray(actuators.real(commanded) * thermal.factor(temperature_c)[..., None])


def save_calibrated(model: CalibratedModel, path: str | Path, header: str = "") -> None:
    lines = [f"# {ln}" for ln in header.splitlines()] if header else []
    lines.append("# UNITS: lengths in mm (see units), gains dimensionless, angles nowhere.")
    text = yaml.safe_dump(_plain(model.to_dict("mm")), sort_keys=False)
    Path(path).write_text("\n".join(lines) + "\n" + text, encoding="utf-8")


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def actuator_correction_from_dict(data: Any, scale: float) -> ActuatorCorrection:
    """Parse an `actuator_corrections` section (offsets in the file's unit, scale -> m)."""
    if data is None:
        return ActuatorCorrection.none()
    if not isinstance(data, dict):
        raise GeometryError(f"actuator_corrections: expected a mapping, got {type(data).__name__}")
    out = []
    for key, sc in (("offset", scale), ("gain", 1.0)):
        vals = data.get(key)
        if not isinstance(vals, dict) or set(vals) != set(LEG_NAMES):
            raise GeometryError(f"actuator_corrections.{key}: expected leg_1..leg_6, got {vals}")
        arr = np.array([_number(vals[n], f"actuator_corrections.{key}.{n}") for n in LEG_NAMES]) * sc
        if not np.all(np.isfinite(arr)):
            raise GeometryError(f"actuator_corrections.{key}: values must be finite, got {arr.tolist()}")
        out.append(arr)
    if np.any(np.abs(out[1]) >= 0.05) or np.any(np.abs(out[0]) >= 0.05):
        raise GeometryError(f"actuator_corrections: |gain| < 0.05 and |offset| < 50 mm expected, got offset "
                            f"{(out[0] * 1e3).tolist()} mm, gain {out[1].tolist()}")
    return ActuatorCorrection(out[0], out[1])


def calibrated_from_dict(data: Any, source: str = "") -> CalibratedModel:
    geom = geometry_from_dict(data, source)
    scale = LENGTH_UNITS[str(data["units"]["length"])]
    act = actuator_correction_from_dict(data.get("actuator_corrections"), scale)
    met = data.get("metrology") or {}
    if not isinstance(met, dict):
        raise GeometryError(f"metrology: expected a mapping (base_frame, reflectors_mm), got {type(met).__name__}")
    info = data.get("calibration") or {}
    if not isinstance(info, dict):
        raise GeometryError(f"calibration: expected a mapping, got {type(info).__name__}")
    try:
        base = Rigid.from_dict(met["base_frame"]) if "base_frame" in met else Rigid.identity()
        refl = np.asarray(met.get("reflectors_mm", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3) * 1e-3
    except (ValueError, KeyError, TypeError) as exc:
        raise GeometryError(f"{source or 'geometry'}: metrology: {exc}") from None
    return CalibratedModel(geom, act, base, refl, dict(info), thermal_from_dict(data.get("thermal_compensation")))


def _number(value: Any, field: str) -> float:
    """A number of a file (bool is not one); GeometryError naming the field and the value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GeometryError(f"{field}: expected a number, got {value!r}")
    return float(value)


def load_calibrated(path: str | Path) -> CalibratedModel:
    """Any geometry file; the calibration sections are optional (identity corrections)."""
    p = Path(path)
    data = read_yaml_file(p, "geometry file")
    try:
        return parse_guarded(lambda d: calibrated_from_dict(d, str(p.resolve())), data, "geometry")
    except GeometryError as exc:
        raise GeometryError(f"geometry file '{p}': {exc}") from None
