"""The simulated cell as it was really built: joint centres displaced from nominal, actuators whose
real lengths differ from what the controller commands, a heavy platform, physical hard stops.

The magnitudes follow what the paper measured on the real MOOG FCS 5000E (joint centre errors
0.43-2.35 mm, Tables 2-3; actuator length errors 0.1-0.9 % of length, Table 4); the signs and the
split into components are our own and are stated in `config/as_built_sim.yaml`.

Frames: the nominal base frame is the world of the simulation (the tracker's base nests are fixed
in it). The as-built base joints A_i^true and platform joints B_i^true (platform frame) are the
nominal ones plus the errors; the true platform pose is the forward kinematics of the true
geometry at the real leg lengths.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.config_file import parse_guarded, read_yaml_file
from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.geometry import LEG_NAMES, LENGTH_UNITS, HexapodGeometry, load_geometry, make_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.types import FloatArray

GRAVITY = 9.80665  # m/s^2


@dataclass
class ActuatorErrors:
    """How a leg's real length differs from what its controller believes (paper Table 4):
    real = offset + (1 + gain) * commanded, per leg, offset (6,) m, gain (6,) dimensionless."""

    offset: FloatArray
    gain: FloatArray

    def real_from_commanded(self, commanded: FloatArray) -> FloatArray:
        return self.offset + (1.0 + self.gain) * commanded

    def commanded_from_real(self, real: FloatArray) -> FloatArray:
        return (real - self.offset) / (1.0 + self.gain)


@dataclass
class AsBuiltCell:
    """Nominal model (what the controller believes) and truth (what the machine is)."""

    nominal: HexapodGeometry
    true: HexapodGeometry
    actuator_errors: ActuatorErrors
    hard_stop_margin: float  # m, physical end of travel beyond the nominal stroke (real length)
    platform_mass: float  # kg, platform plus payload
    centre_of_mass: FloatArray  # (3,) m, platform frame
    source: str = ""

    def __post_init__(self) -> None:
        self.true_kin = Kinematics(self.true)
        self.nominal_kin = Kinematics(self.nominal)

    @property
    def base_joint_errors(self) -> FloatArray:
        """(6, 3) m: as-built minus nominal base joints."""
        return np.asarray(self.true.base_joints - self.nominal.base_joints)

    @property
    def platform_joint_errors(self) -> FloatArray:
        """(6, 3) m: as-built minus nominal platform joints (platform frame)."""
        return np.asarray(self.true.platform_joints - self.nominal.platform_joints)

    @property
    def hard_stop_min(self) -> FloatArray:
        """(6,) real length at which each leg hits its lower mechanical stop, m."""
        return np.asarray(self.actuator_errors.real_from_commanded(self.nominal.stroke_min) - self.hard_stop_margin)

    @property
    def hard_stop_max(self) -> FloatArray:
        return np.asarray(self.actuator_errors.real_from_commanded(self.nominal.stroke_max) + self.hard_stop_margin)

    def leg_loads(self, position: FloatArray, rotation: FloatArray) -> FloatArray:
        """Axial force (6,) N each leg carries to hold the platform's weight at a pose (statics
        J^T f = -W_gravity, positive = leg in compression). Uses the true geometry."""
        jac = self.true_kin.jacobian(position, rotation)[0]
        com = rotation @ self.centre_of_mass
        force = np.array([0.0, 0.0, -self.platform_mass * GRAVITY])
        wrench = np.concatenate([force, np.cross(com, force)])
        return np.asarray(-np.linalg.solve(jac.T, wrench))


def _per_leg_vectors(data: Any, what: str, scale: float) -> FloatArray:
    if not isinstance(data, dict):
        raise GeometryError(f"{what}: expected a mapping leg_1..leg_6 -> [dx, dy, dz]")
    missing = [n for n in LEG_NAMES if n not in data]
    unknown = [k for k in data if k not in LEG_NAMES]
    if missing or unknown:
        raise GeometryError(f"{what}: missing {missing}, unknown {unknown}")
    out = np.zeros((6, 3))
    for i, n in enumerate(LEG_NAMES):
        v = np.asarray(data[n], dtype=np.float64).reshape(-1)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise GeometryError(f"{what}.{n}: expected 3 finite numbers, got {data[n]!r}")
        out[i] = v * scale
    return out


def _per_leg_scalars(data: Any, what: str, scale: float) -> FloatArray:
    if not isinstance(data, dict):
        raise GeometryError(f"{what}: expected a mapping leg_1..leg_6 -> value")
    missing = [n for n in LEG_NAMES if n not in data]
    if missing:
        raise GeometryError(f"{what}: missing {missing}")
    out = np.array([float(data[n]) for n in LEG_NAMES]) * scale
    if not np.all(np.isfinite(out)):
        raise GeometryError(f"{what}: values must be finite, got {out.tolist()}")
    return out


def load_as_built(path: str | Path, nominal_path: str | Path | None = None,
                  geometry_dir: str | Path | None = None) -> AsBuiltCell:
    """Read an as-built cell file (the format of config/as_built_sim.yaml, documented there and in the
    README); GeometryError on refusal. Its `nominal_geometry` is looked up next to the file, then in
    `geometry_dir` (the package's config directory, for a user's file kept elsewhere)."""
    p = Path(path)
    data = read_yaml_file(p, "as-built file")
    return parse_guarded(lambda d: _as_built_from_dict(d, p, nominal_path, geometry_dir), data, f"as-built file '{p}'")


def _as_built_from_dict(data: Any, p: Path, nominal_path: str | Path | None,
                        geometry_dir: str | Path | None) -> AsBuiltCell:
    try:
        if not isinstance(data, dict):
            raise GeometryError("expected a mapping at top level")
        unit = str((data.get("units") or {}).get("length", ""))
        if unit not in LENGTH_UNITS:
            raise GeometryError(f"units.length must be one of {list(LENGTH_UNITS)}, got '{unit}'")
        scale = LENGTH_UNITS[unit]
        name = str(data.get("nominal_geometry", "moog_5000e.yaml"))
        nominal_file = Path(nominal_path) if nominal_path else p.parent / name
        if not nominal_path and not nominal_file.is_file() and not Path(name).is_absolute() and geometry_dir:
            # a user's machine file elsewhere names one of the package's geometries (the nominal 5000E)
            nominal_file = Path(geometry_dir) / name
        nominal = load_geometry(nominal_file)
        da = _per_leg_vectors(data.get("base_joint_errors"), "base_joint_errors", scale)
        db = _per_leg_vectors(data.get("platform_joint_errors"), "platform_joint_errors", scale)
        act = data.get("actuator_errors") or {}
        offset = _per_leg_scalars(act.get("offset"), "actuator_errors.offset", scale)
        gain = _per_leg_scalars(act.get("gain"), "actuator_errors.gain", 1.0)
        if np.any(np.abs(gain) > 0.05):
            raise GeometryError(f"actuator_errors.gain: |gain| must be below 0.05 (5 %), got {gain.tolist()}")
        true = make_geometry(f"{nominal.name} (as built, simulated)", nominal.base_joints + da,
                             nominal.platform_joints + db, nominal.stroke_min, nominal.stroke_max, source=str(p))
        margin = float(data.get("hard_stop_margin", 3.0)) * scale
        mass = float(data.get("platform_mass_kg", 2500.0))
        com = np.asarray(data.get("centre_of_mass", [0.0, 0.0, 0.0]), dtype=np.float64) * scale
        if not (margin >= 0 and np.isfinite(mass) and mass >= 0 and com.shape == (3,) and np.all(np.isfinite(com))):
            raise GeometryError(f"hard_stop_margin >= 0, platform_mass_kg >= 0 and centre_of_mass [3] required; got "
                                f"{margin}, {mass}, {com.tolist()}")
    except GeometryError as exc:
        raise GeometryError(f"as-built file '{p}': {exc}") from None
    return AsBuiltCell(nominal, true, ActuatorErrors(offset, gain), margin, mass, com, str(p.resolve()))
