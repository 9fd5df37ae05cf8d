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

from dataclasses import dataclass, field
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
    """How a leg's real length differs from what its controller believes, per leg:

        real = offset + (1 + gain) * commanded + amplitude * sin(2 pi commanded / period + phase)

    The first two terms are the paper's (Table 4) and what the calibration fits; the last is the lead
    screw's periodic error (a lead error that repeats every turn of the screw), which the fitted model
    cannot follow: zero amplitude by default. offset, amplitude, period (6,) m; gain (6,); phase (6,) rad."""

    offset: FloatArray
    gain: FloatArray
    amplitude: FloatArray = field(default_factory=lambda: np.zeros(6))
    period: FloatArray = field(default_factory=lambda: np.full(6, 0.010))
    phase: FloatArray = field(default_factory=lambda: np.zeros(6))

    def real_from_commanded(self, commanded: FloatArray) -> FloatArray:
        c = np.asarray(commanded, dtype=np.float64)
        real = self.offset + (1.0 + self.gain) * c
        if np.any(self.amplitude):
            real = real + self.amplitude * np.sin(2.0 * np.pi * c / self.period + self.phase)
        return np.asarray(real)

    def commanded_from_real(self, real: FloatArray) -> FloatArray:
        r = np.asarray(real, dtype=np.float64)
        c = (r - self.offset) / (1.0 + self.gain)
        if np.any(self.amplitude):  # Newton (monotonic: 2 pi amplitude / period < 1 + gain, checked on load)
            k = 2.0 * np.pi / self.period
            for _ in range(5):
                c = c - (self.offset + (1.0 + self.gain) * c + self.amplitude * np.sin(k * c + self.phase) - r) / (
                    (1.0 + self.gain) + self.amplitude * k * np.cos(k * c + self.phase))
        return np.asarray(c)

    @property
    def length_map(self) -> FloatArray:
        """(5, 6): offset, gain, amplitude, period, phase (the compiled actuator kernel's form)."""
        return np.vstack([self.offset, self.gain, self.amplitude, self.period, self.phase])


#: steel's linear expansion, 1/K (the legs' tubes and screws)
STEEL_EXPANSION = 11.7e-6
#: the largest linear expansion a file or a calibration takes, 1/K (aluminium is 23e-6)
MAX_EXPANSION = 1e-4


def expansion_problem(value: float, field: str) -> str:
    """'' for a linear expansion coefficient in [0, MAX_EXPANSION] 1/K; else the message naming `field`."""
    if np.isfinite(value) and 0.0 <= value <= MAX_EXPANSION:
        return ""
    return f"{field} must be in [0, {MAX_EXPANSION:g}] 1/K (steel 11.7e-6), got {value}"


@dataclass
class ThermalDrift:
    """The legs grow with the cell's temperature: every real length is multiplied by
    1 + expansion (T(t) - reference), T piecewise linear through `profile` (times (K,) s since the
    machine started, temperatures (K,) deg C), held at its ends. The base and the platform are taken
    at the reference temperature (their growth moves the joints; not modelled)."""

    expansion: float  # 1/K
    reference: float  # deg C
    times: FloatArray  # (K,) s, increasing
    temperatures: FloatArray  # (K,) deg C

    def temperature(self, t: FloatArray | float) -> FloatArray:
        return np.asarray(np.interp(np.asarray(t, dtype=np.float64), self.times, self.temperatures))

    def growth(self, t: FloatArray | float) -> FloatArray:
        """Relative length change (shape of t) at time t (s since start)."""
        return np.asarray(self.expansion * (self.temperature(t) - self.reference))


@dataclass
class Settling:
    """How each leg's rod settles after its nut stops (as-built `settling`): the leg's share of the
    platform (platform_mass / 6) on the leg's axial stiffness, a mode of `frequency` (6,) Hz with
    `damping_ratio` (6,) of structural damping, against the Coulomb friction `guide_friction` (6,) N of
    the rod's guide and seals (core.kernels.rod_settle). The six legs ring independently: the
    platform's six coupled modes taken one per leg. A rod rings down by about 4 friction / stiffness a
    cycle and stops anywhere within friction / stiffness of where the nut put it."""

    frequency: FloatArray  # (6,) Hz
    damping_ratio: FloatArray  # (6,)
    guide_friction: FloatArray  # (6,) N
    leg_mass: float  # kg, the platform's share each leg carries

    @property
    def stiffness(self) -> FloatArray:
        """(6,) N/m: the leg's axial stiffness the mode implies."""
        return np.asarray(self.leg_mass * (2.0 * np.pi * self.frequency) ** 2)

    @property
    def friction_band(self) -> FloatArray:
        """(6,) m: how far from its rest length a rod can stick (friction / stiffness)."""
        return np.asarray(self.guide_friction / self.stiffness)

    @property
    def kernel_rows(self) -> FloatArray:
        """(3, 6): omega (rad/s), zeta, friction acceleration (m/s^2), the actuator kernel's rows."""
        return np.vstack([2.0 * np.pi * self.frequency, self.damping_ratio, self.guide_friction / self.leg_mass])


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
    thermal: ThermalDrift | None = None  # the legs' thermal growth; None: a cell at its reference temperature
    #: (6,) m, each actuator's lost motion (backlash and the screw's friction wind-up): the rod follows the
    #: nut, which the encoder measures, within this dead band; None: none
    lost_motion: FloatArray | None = None
    settling: Settling | None = None  # the rods' ringing after a stop; None: rods rigid on their nuts

    def leg_growth(self, t: float) -> float:
        """Relative growth of every leg at t (s since the machine started); 0 without thermal drift."""
        return 0.0 if self.thermal is None else float(self.thermal.growth(t))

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
        amp, period, phase = _periodic_error(data.get("lead_screw_periodic_error"), scale, gain)
        thermal = _thermal(data.get("thermal"))
        lost = data.get("lost_motion")
        lost_motion = None if lost is None else _per_leg_or_one(lost, "lost_motion", scale)
        if lost_motion is not None and not np.all((lost_motion >= 0) & (lost_motion <= 1e-3)):
            raise GeometryError(f"lost_motion: each leg's must be in [0, 1] mm, got {(lost_motion / scale).tolist()} "
                                f"{unit}")
        settling = _settling(data.get("settling"), float(data.get("platform_mass_kg", 2500.0)))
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
    return AsBuiltCell(nominal, true, ActuatorErrors(offset, gain, amp, period, phase), margin, mass, com,
                       str(p.resolve()), thermal, lost_motion, settling)


def _thermal(data: Any) -> ThermalDrift | None:
    """`thermal` (optional): expansion_per_kelvin (default steel's), reference_c, profile_c
    [[t_s, T_c], ...] (t increasing from 0). Absent: no thermal drift."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise GeometryError("thermal: expected a mapping with expansion_per_kelvin, reference_c, profile_c")
    unknown = sorted(set(data) - {"expansion_per_kelvin", "reference_c", "profile_c"})
    if unknown or "profile_c" not in data:
        raise GeometryError(f"thermal: needs profile_c (expansion_per_kelvin, reference_c optional); unknown keys "
                            f"{unknown}")
    try:
        expansion = float(data.get("expansion_per_kelvin", STEEL_EXPANSION))
        reference = float(data.get("reference_c", 20.0))
        prof = np.asarray(data["profile_c"], dtype=np.float64)
    except (TypeError, ValueError):
        raise GeometryError(f"thermal: numbers expected, got {data!r}") from None
    if prof.ndim != 2 or prof.shape[1] != 2 or prof.shape[0] < 1 or not np.all(np.isfinite(prof)):
        raise GeometryError(f"thermal.profile_c: expected [[t_s, T_c], ...] of finite numbers, got {data['profile_c']!r}")
    if np.any(np.diff(prof[:, 0]) <= 0) or prof[0, 0] < 0:
        raise GeometryError(f"thermal.profile_c: times must start at 0 or later and increase, got {prof[:, 0].tolist()}")
    if problem := expansion_problem(expansion, "thermal.expansion_per_kelvin"):
        raise GeometryError(problem)
    if not np.isfinite(reference):
        raise GeometryError(f"thermal.reference_c must be finite, got {reference}")
    if np.any(np.abs(prof[:, 1] - reference) > 30.0):
        raise GeometryError(f"thermal.profile_c: temperatures more than 30 K from reference_c {reference}: "
                            f"{prof[:, 1].tolist()}")
    return ThermalDrift(expansion, reference, prof[:, 0].copy(), prof[:, 1].copy())


#: the settling mode's frequency range, Hz: below, no machine; above, the servo's 1 kHz (500 Hz at the
#: slowest) substeps no longer resolve it
SETTLING_FREQUENCY_RANGE = (0.5, 150.0)


def _settling(data: Any, platform_mass: float) -> Settling | None:
    """`settling` (optional): frequency_hz, damping_ratio, guide_friction_n; each one value or per leg.
    Absent: rigid rods."""
    if data is None:
        return None
    keys = {"frequency_hz", "damping_ratio", "guide_friction_n"}
    if not isinstance(data, dict) or set(data) != keys:
        got = sorted(data) if isinstance(data, dict) else repr(data)
        raise GeometryError(f"settling: expected a mapping with exactly {sorted(keys)}, got {got}")
    freq = _per_leg_or_one(data["frequency_hz"], "settling.frequency_hz", 1.0)
    zeta = _per_leg_or_one(data["damping_ratio"], "settling.damping_ratio", 1.0)
    friction = _per_leg_or_one(data["guide_friction_n"], "settling.guide_friction_n", 1.0)
    lo, hi = SETTLING_FREQUENCY_RANGE
    if not np.all((freq >= lo) & (freq <= hi)):
        raise GeometryError(f"settling.frequency_hz: each leg's must be in [{lo}, {hi}] Hz, got {freq.tolist()}")
    if not np.all((zeta >= 0) & (zeta <= 2)):
        raise GeometryError(f"settling.damping_ratio: each leg's must be in [0, 2], got {zeta.tolist()}")
    if not np.all((friction >= 0) & (friction <= 1e4)):
        raise GeometryError(f"settling.guide_friction_n: each leg's must be in [0, 10000] N, got {friction.tolist()}")
    if not (np.isfinite(platform_mass) and platform_mass > 0):
        raise GeometryError(f"settling: needs platform_mass_kg > 0 (the mass that rings), got {platform_mass}")
    return Settling(freq, zeta, friction, platform_mass / 6.0)


def _per_leg_or_one(data: Any, what: str, scale: float) -> FloatArray:
    """One value for every leg, or a mapping leg_1..leg_6 -> value."""
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        v = np.full(6, float(data) * scale)
        if not np.all(np.isfinite(v)):
            raise GeometryError(f"{what}: must be finite, got {data!r}")
        return v
    return _per_leg_scalars(data, what, scale)


def _periodic_error(data: Any, scale: float, gain: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`lead_screw_periodic_error` (optional): amplitude (length unit), period (length unit, the screw
    lead), phase_deg; each one value or per leg. Absent: no periodic error."""
    if data is None:
        return np.zeros(6), np.full(6, 0.010), np.zeros(6)
    if not isinstance(data, dict):
        raise GeometryError("lead_screw_periodic_error: expected a mapping with amplitude, period, phase_deg")
    unknown = sorted(set(data) - {"amplitude", "period", "phase_deg"})
    if unknown or "amplitude" not in data or "period" not in data:
        raise GeometryError(f"lead_screw_periodic_error: needs amplitude and period (phase_deg optional); "
                            f"unknown keys {unknown}")
    amp = _per_leg_or_one(data["amplitude"], "lead_screw_periodic_error.amplitude", scale)
    period = _per_leg_or_one(data["period"], "lead_screw_periodic_error.period", scale)
    phase = np.radians(_per_leg_or_one(data.get("phase_deg", 0.0), "lead_screw_periodic_error.phase_deg", 1.0))
    if np.any(amp < 0) or np.any(period <= 0):
        raise GeometryError(f"lead_screw_periodic_error: amplitude >= 0 and period > 0 required, got amplitude "
                            f"{(amp / scale).tolist()}, period {(period / scale).tolist()}")
    slope = 2.0 * np.pi * amp / period
    if np.any(slope >= 0.5 * (1.0 + gain)):
        raise GeometryError(f"lead_screw_periodic_error: 2 pi amplitude / period must stay below 0.5 (the length "
                            f"must grow with the command), got {slope.round(4).tolist()}")
    return amp, period, phase
