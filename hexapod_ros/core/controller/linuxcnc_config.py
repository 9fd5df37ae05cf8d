"""A LinuxCNC 2.9 machine configuration written from a geometry or calibrated model (paper §4: the
calibrated model in the open motion controller).

What LinuxCNC holds, and where (machine units mm and degrees, the INI's own units; SI everywhere else):
  world frame      the model's base frame; X Y Z the platform frame's origin, A B C its roll, pitch, yaw
                   (R = Rz(C) Ry(B) Rx(A), genhexkins' convention)
  joints           one per leg: joint N's position is leg N+1's geometric length |p + R B_i - A_i| (mm);
                   its limits are the model's stroke
  kinematics       genhexkins with the model's joint centres (base.N = A_i, platform.N = B_i)
  corrections      the actuator correction (offset, gain), the thermal compensation at the cell temperature
                   the file is written for, or an as-built cell's actuator errors: in each joint's
                   compensation table (COMP_FILE, type 1), so that joint.N.motor-pos-cmd is the drive
                   length that gives the geometric one
  homing           absolute length encoders: homing takes the encoder's reading, no search, no move

Compensation and homing. motion writes motor-pos-cmd = joint position + comp + motor-offset. The table
holds comp(L) = drive(L) - L - (drive(L_home) - L_home) and HOME_OFFSET = L_home - drive(L_home), which
makes motor-offset = drive(L_home) - L_home after homing: motor-pos-cmd = drive(L) at every L, and a drive
that starts at home reads as the geometric home length before any move. (LinuxCNC holds a joint's
compensation while the joint stands still and ramps a change in at half the joint's limits: a machine
that powers up away from home reads a joint position off by comp at its length until that joint moves;
the comp is the model's gain times the distance from home, a fraction of a millimetre on the 5000E.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import CalibratedModel, command_at
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.types import FloatArray

#: LinuxCNC's servo period, s: the INI's SERVO_PERIOD (ns) of both configurations written here and in
#: linuxcnc_driver_config, and the period the LinuxCNC driver node's servo clock runs on
SERVO_PERIOD = 1e-3

#: LinuxCNC's limit of compensation triplets per joint (motion's table)
MAX_COMP_ENTRIES = 256
#: a compensation table's interpolation error bound, m (a tenth of the 1 um the controller is checked to)
COMP_TOLERANCE = 1e-7
#: the table reaches this far beyond the stroke, m (LinuxCNC holds the end values beyond the table)
COMP_MARGIN = 0.005
#: genhexkins' forward kinematics gives up when the summed leg-length error of an iteration exceeds this
#: (mm): its default 500 fails most solves started from home on a 1.2 m hexapod like the 5000E
FK_MAX_ERROR_MM = 1.0e4
FK_CONVERGENCE_MM = 1.0e-9
FK_ITERATION_LIMIT = 120


@dataclass(frozen=True)
class MotionLimits:
    """The cell's speed limits, SI: leg (m/s, m/s^2), TCP linear (m/s, m/s^2), angular (rad/s, rad/s^2)."""

    leg_velocity: float
    leg_acceleration: float
    linear_velocity: float
    linear_acceleration: float
    angular_velocity: float
    angular_acceleration: float

    def __post_init__(self) -> None:
        for name in ("leg_velocity", "leg_acceleration", "linear_velocity", "linear_acceleration",
                     "angular_velocity", "angular_acceleration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ConfigurationError(f"motion limit {name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class ControllerModel:
    """What the controller holds: the kinematic geometry (A_i, B_i, stroke), the drive length each geometric
    leg length needs (`drive`: (N, 6) m -> (N, 6) m), the home pose and a description for the files."""

    geometry: HexapodGeometry
    drive: Callable[[FloatArray], FloatArray]
    home_position: FloatArray  # (3,) m, base frame
    home_rotation: FloatArray  # (3, 3)
    description: str
    home_lengths: FloatArray  # (6,) m, the geometric leg lengths at the home pose


@dataclass(frozen=True)
class CompensationTable:
    """One joint's COMP_FILE (type 1): nominal geometric lengths (K,) and trims (K,), m."""

    nominal: FloatArray
    trim: FloatArray

    def text(self) -> str:
        return "".join(f"{n * 1e3:.9f} {t * 1e3:.9f} {t * 1e3:.9f}\n" for n, t in zip(self.nominal, self.trim, strict=True))

    def at(self, lengths: FloatArray) -> FloatArray:
        """The trim motion interpolates at geometric lengths (M,), m (held beyond the ends)."""
        return np.asarray(np.interp(lengths, self.nominal, self.trim))


def _home(kin: Kinematics) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The home pose (3,), (3, 3) and its geometric leg lengths (6,), m."""
    p, r = kin.home_position.copy(), kin.home_rotation.copy()
    return p, r, kin.leg_lengths(p[None], r[None])[0]


def compensation_tables(model: ControllerModel) -> tuple[list[CompensationTable], FloatArray, FloatArray]:
    """Per joint, the table of comp(L) = drive(L) - L - (drive(L_home) - L_home) over the stroke plus
    COMP_MARGIN, with as few entries as keep the interpolation within COMP_TOLERANCE (a linear correction:
    2, and the home length: a node of every table); returns (tables, L_home (6,), drive(L_home) (6,)). ConfigurationError
    when 256 entries do not."""
    g = model.geometry
    l_home = model.home_lengths
    d_home = np.asarray(model.drive(l_home[None]))[0]
    c_home = d_home - l_home
    lo, hi = g.stroke_min - COMP_MARGIN, g.stroke_max + COMP_MARGIN
    k = 2
    while True:
        grid = lo[None, :] + (hi - lo)[None, :] * np.linspace(0.0, 1.0, k)[:, None]  # (k, 6)
        tables = []
        for i in range(6):
            # the home length is a node of every table (a grid node within a micrometre of it gives way): comp(L_home)
            # = 0 as LinuxCNC interpolates it, not only to the table's tolerance (the joint homes from its absolute
            # encoder there)
            nodes = np.sort(np.append(grid[np.abs(grid[:, i] - l_home[i]) > 1e-6, i], l_home[i]))
            lengths = np.repeat(l_home[None, :], nodes.size, axis=0)
            lengths[:, i] = nodes
            trim = np.asarray(model.drive(lengths))[:, i] - nodes - c_home[i]
            if not np.all(np.isfinite(trim)):
                raise ConfigurationError("the model's drive lengths are not finite over the stroke")
            trim[np.flatnonzero(nodes == l_home[i])] = 0.0  # exactly: drive(L_home) - L_home - c_home but for rounding
            tables.append(CompensationTable(nodes, trim))
        probe = lo[None, :] + (hi - lo)[None, :] * np.linspace(0.0, 1.0, 8 * (k - 1) + 1)[:, None]
        exact = np.asarray(model.drive(probe)) - probe - c_home
        err = max(float(np.max(np.abs(t.at(probe[:, i]) - exact[:, i]))) for i, t in enumerate(tables))
        if err <= COMP_TOLERANCE:
            break
        if k >= MAX_COMP_ENTRIES - 1:
            raise ConfigurationError(f"the actuator correction needs more than {MAX_COMP_ENTRIES} compensation entries "
                                     f"to stay within {COMP_TOLERANCE * 1e6:.3f} um (it is {err * 1e6:.3f} um)")
        k = min(2 * k - 1, MAX_COMP_ENTRIES - 1)  # and the home node
    return tables, l_home, d_home


def _mm(v: float) -> str:
    return f"{v * 1e3:.6f}"


def _xyz_mm(v: FloatArray) -> list[str]:
    return [f"{x * 1e3:.9f}" for x in v]


@dataclass(frozen=True)
class LinuxCncConfig:
    """The files of one machine configuration: name -> text, and which are executable."""

    files: dict[str, str]
    executable: frozenset[str]
    ini_name: str

    def write(self, out_dir: Path) -> Path:
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, text in self.files.items():
            path = out_dir / name
            path.write_text(text, encoding="utf-8")
            if name in self.executable:
                path.chmod(0o755)
        return out_dir / self.ini_name


HEADLESS_DISPLAY = """#!/bin/sh
# hexapod_ros: LinuxCNC's DISPLAY when no screen is asked for. LinuxCNC runs until this program ends:
# stop it with SIGTERM (or SIGINT) to the linuxcnc script's process group, and the script cleans up.
trap 'exit 0' TERM INT HUP
while :; do sleep 3600 & wait $!; done
"""


def linuxcnc_config(model: ControllerModel, limits: MotionLimits, display: str = "") -> LinuxCncConfig:
    """The INI, HAL files, compensation tables and tool table of a LinuxCNC machine for `model`.
    `display` '' runs without a screen (a program that waits for SIGTERM); else a LinuxCNC display
    (axis, gmoccapy, ...)."""
    g = model.geometry
    if display and not all(c.isalnum() or c in "_-." for c in display):
        raise ConfigurationError(f"display must be a LinuxCNC display program's name, got {display!r}")
    tables, l_home, d_home = compensation_tables(model)
    from hexapod_ros.core.model.orientation import matrix_to_rpy

    roll, pitch, yaw = (float(np.degrees(v[0])) for v in matrix_to_rpy(model.home_rotation[None]))
    hp = model.home_position * 1e3
    reach = float(np.max(np.linalg.norm(g.base_joints[:, :2], axis=1)) + np.max(g.stroke_max))
    leg_v, leg_a = limits.leg_velocity * 1e3, limits.leg_acceleration * 1e3
    lin_v, lin_a = limits.linear_velocity * 1e3, limits.linear_acceleration * 1e3
    ang_v, ang_a = np.degrees(limits.angular_velocity), np.degrees(limits.angular_acceleration)
    desc = model.description.replace("\n", " ")
    ini = [
        "# LinuxCNC machine configuration written by hexapod_ros (`hexapod controller-config linuxcnc`) for:",
        f"#   {desc}",
        "# UNITS: machine units are millimetres and degrees (LINEAR_UNITS, ANGULAR_UNITS); times in s; the",
        "# SERVO_PERIOD in ns. World X Y Z = the model's base frame (mm); A B C = the platform's roll, pitch, yaw",
        "# (deg, R = Rz(C) Ry(B) Rx(A)). Joint N = leg N+1's geometric length (mm).",
        "# LinuxCNC enforces the joint limits (the stroke) and the speed limits below. It does NOT enforce the",
        "# joint cone angles, leg interference, the singularity margin or the work envelope: only hexapod_ros's",
        "# workspace guard does. Never drive the machine from LinuxCNC's own interfaces past the guard.",
        "",
        "[EMC]",
        "VERSION = 1.1",
        f"MACHINE = hexapod_ros {desc[:60]}",
        "DEBUG = 0",
        "",
        "[DISPLAY]",
        f"DISPLAY = {display or './hexapod_headless_display'}",
        "CYCLE_TIME = 0.100",
        "POSITION_OFFSET = RELATIVE",
        "POSITION_FEEDBACK = ACTUAL",
        "MAX_FEED_OVERRIDE = 1.0",
        "GEOMETRY = XYZABC",
        "",
        "[RS274NGC]",
        "PARAMETER_FILE = hexapod.var",
        "RS274NGC_STARTUP_CODE = G21 G90 G40 G49 G94 G17",
        "",
        "[EMCMOT]",
        "EMCMOT = motmod",
        "COMM_TIMEOUT = 1.0",
        f"SERVO_PERIOD = {round(SERVO_PERIOD * 1e9)}",
        "",
        "[TASK]",
        "TASK = milltask",
        "CYCLE_TIME = 0.001",
        "",
        "[HAL]",
        "HALFILE = core.hal",
        "HALFILE = kinematics.hal",
        "# the drives: the simulated ones for rehearsal; on the machine, replace by drives_machine.hal (docs/linuxcnc.md)",
        "HALFILE = drives_sim.hal",
        "",
        "[TRAJ]",
        "COORDINATES = X Y Z A B C",
        "LINEAR_UNITS = mm",
        "ANGULAR_UNITS = degree",
        f"HOME = {hp[0]:.6f} {hp[1]:.6f} {hp[2]:.6f} {roll:.9f} {pitch:.9f} {yaw:.9f}",
        f"DEFAULT_LINEAR_VELOCITY = {lin_v:.6f}",
        f"MAX_LINEAR_VELOCITY = {lin_v:.6f}",
        f"DEFAULT_LINEAR_ACCELERATION = {lin_a:.6f}",
        f"MAX_LINEAR_ACCELERATION = {lin_a:.6f}",
        f"DEFAULT_ANGULAR_VELOCITY = {ang_v:.6f}",
        f"MAX_ANGULAR_VELOCITY = {ang_v:.6f}",
        "",
        "[EMCIO]",
        "EMCIO = io",
        "CYCLE_TIME = 0.100",
        "TOOL_TABLE = tool.tbl",
        "",
        "[KINS]",
        "KINEMATICS = genhexkins",
        "JOINTS = 6",
    ]
    for i in range(6):
        ini += [
            "",
            f"[JOINT_{i}]",
            f"# {LEG_NAMES[i]}: geometric length (mm); the drive length is motor-pos-cmd (comp_{LEG_NAMES[i]}.tbl)",
            "TYPE = LINEAR",
            f"MIN_LIMIT = {_mm(g.stroke_min[i])}",
            f"MAX_LIMIT = {_mm(g.stroke_max[i])}",
            f"MAX_VELOCITY = {leg_v:.6f}",
            f"MAX_ACCELERATION = {leg_a:.6f}",
            "FERROR = 1.0",
            "MIN_FERROR = 0.1",
            "HOME_SEARCH_VEL = 0",
            "HOME_LATCH_VEL = 0",
            "HOME_ABSOLUTE_ENCODER = 2",
            f"HOME_OFFSET = {(l_home[i] - d_home[i]) * 1e3:.9f}",
            f"HOME = {_mm(l_home[i])}",
            "HOME_SEQUENCE = 0",
            f"COMP_FILE = comp_{LEG_NAMES[i]}.tbl",
            "COMP_FILE_TYPE = 1",
        ]
    for axis, lo, hi, v, a in (("X", -reach, reach, lin_v, lin_a), ("Y", -reach, reach, lin_v, lin_a),
                               ("Z", 0.0, float(np.max(g.stroke_max)), lin_v, lin_a)):
        ini += ["", f"[AXIS_{axis}]", f"MIN_LIMIT = {lo * 1e3:.3f}", f"MAX_LIMIT = {hi * 1e3:.3f}",
                f"MAX_VELOCITY = {v:.6f}", f"MAX_ACCELERATION = {a:.6f}"]
    for axis in "ABC":
        ini += ["", f"[AXIS_{axis}]", "MIN_LIMIT = -89.0", "MAX_LIMIT = 89.0",
                f"MAX_VELOCITY = {ang_v:.6f}", f"MAX_ACCELERATION = {ang_a:.6f}"]
    core = [
        "# hexapod_ros: motion, kinematics module, the servo thread (1 ms), I/O and the E-stop chain.",
        "loadrt [KINS]KINEMATICS",
        "loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD num_joints=[KINS]JOINTS",
        "addf motion-command-handler servo-thread",
        "addf motion-controller servo-thread",
        "# E-stop: the simulated machine loops it; on the machine, wire the real E-stop chain here",
        "net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in",
        "net tool-prep-loop iocontrol.0.tool-prepare => iocontrol.0.tool-prepared",
        "net tool-change-loop iocontrol.0.tool-change => iocontrol.0.tool-changed",
    ]
    kins = [
        "# hexapod_ros: genhexkins with the model's joint centres, mm. base.N = A_i in the base (world) frame,",
        "# platform.N = B_i in the platform frame; joint N is leg N+1. genhexkins.tool-offset is left at 0 and",
        "# unconnected: a tool length offset (G43) must not move the kinematic model's joint centres.",
        f"# model: {desc}",
    ]
    for i in range(6):
        for part, pts in (("base", g.base_joints), ("platform", g.platform_joints)):
            for c, mm in zip("xyz", _xyz_mm(pts[i]), strict=True):
                kins.append(f"setp genhexkins.{part}.{i}.{c} {mm}")
    kins += [f"setp genhexkins.max-error {FK_MAX_ERROR_MM}",
             f"setp genhexkins.convergence-criterion {FK_CONVERGENCE_MM}",
             f"setp genhexkins.limit-iterations {FK_ITERATION_LIMIT}"]
    sim = [
        "# hexapod_ros: simulated drives for rehearsal. Each is an absolute length encoder that starts at the",
        "# home drive length, follows joint.N.motor-pos-cmd while the amplifier is enabled, holds while not.",
        "# delta = motor-pos-cmd - home, taken while enabled (lowpass with gain 0: held unless load);",
        "# motor-pos-fb = home + delta.",
        "loadrt sum2 names=" + ",".join(f"drv{i}-cmd,drv{i}-fb" for i in range(6)),
        "loadrt lowpass names=" + ",".join(f"drv{i}-hold" for i in range(6)),
    ]
    for i in range(6):
        home = f"{d_home[i] * 1e3:.9f}"
        sim += [
            f"# {LEG_NAMES[i]}: home drive length {home} mm",
            f"addf drv{i}-cmd servo-thread", f"addf drv{i}-hold servo-thread",
            f"addf drv{i}-fb servo-thread",
            f"setp drv{i}-cmd.gain0 1.0", f"setp drv{i}-cmd.gain1 0.0", f"setp drv{i}-cmd.offset -{home}",
            f"setp drv{i}-fb.gain0 1.0", f"setp drv{i}-fb.gain1 0.0", f"setp drv{i}-fb.offset {home}",
            f"setp drv{i}-hold.gain 0.0",
            f"net j{i}-enable joint.{i}.amp-enable-out => drv{i}-hold.load",
            f"net j{i}-motor-cmd joint.{i}.motor-pos-cmd => drv{i}-cmd.in0",
            f"net j{i}-delta-cmd drv{i}-cmd.out => drv{i}-hold.in",
            f"net j{i}-delta drv{i}-hold.out => drv{i}-fb.in0",
            f"net j{i}-motor-fb drv{i}-fb.out => joint.{i}.motor-pos-fb",
        ]
    machine = [
        "# hexapod_ros: the place for the machine's drives (replaces drives_sim.hal in the INI's [HAL]).",
        "# Per joint N (leg N+1): joint.N.motor-pos-cmd is the DRIVE length (mm) to command, joint.N.motor-pos-fb",
        "# must be the drive's absolute length encoder (mm, the same scale), joint.N.amp-enable-out enables the",
        "# amplifier, joint.N.amp-fault-in reports its fault. The joint position motion shows is the geometric",
        "# length; the compensation tables carry the difference. Wire the E-stop chain in core.hal too.",
        "# Example for a Mesa card (names depend on the card and firmware):",
        "#   loadrt hostmot2",
        "#   loadrt hm2_eth board_ip=10.10.10.10",
        "#   addf hm2_7i96.0.read servo-thread",
        "#   net j0-motor-cmd joint.0.motor-pos-cmd => hm2_7i96.0.stepgen.00.position-cmd",
        "#   net j0-motor-fb  hm2_7i96.0.encoder.00.position => joint.0.motor-pos-fb",
        "#   net j0-enable    joint.0.amp-enable-out => hm2_7i96.0.stepgen.00.enable",
        "#   addf hm2_7i96.0.write servo-thread",
    ]
    files = {
        "hexapod.ini": "\n".join(ini) + "\n",
        "core.hal": "\n".join(core) + "\n",
        "kinematics.hal": "\n".join(kins) + "\n",
        "drives_sim.hal": "\n".join(sim) + "\n",
        "drives_machine.hal": "\n".join(machine) + "\n",
        "tool.tbl": "T1 P1 ;no tool: the platform frame is the controlled point\n",
        "hexapod.var": "",
    }
    for i, t in enumerate(tables):
        files[f"comp_{LEG_NAMES[i]}.tbl"] = (t.text())
    executable: frozenset[str] = frozenset()
    if not display:
        files["hexapod_headless_display"] = HEADLESS_DISPLAY
        executable = frozenset({"hexapod_headless_display"})
    return LinuxCncConfig(files, executable, "hexapod.ini")


def controller_model_from_calibrated(cal: CalibratedModel, temperature_c: float | None = None) -> ControllerModel:
    """A geometry or calibrated model: drive(L) = the actuator correction's command for L, after the thermal
    compensation at `temperature_c` (deg C; None: the lengths as calibrated). ConfigurationError for a
    temperature with no compensation in the model to apply it."""
    if temperature_c is not None:
        if cal.thermal is None:
            raise ConfigurationError(f"temperature_c = {temperature_c} given, but the model has no thermal_compensation "
                                     "section to apply it with")
        if not (np.isfinite(temperature_c) and -50.0 <= temperature_c <= 150.0):
            raise ConfigurationError(f"temperature_c must be in [-50, 150] deg C, got {temperature_c}")
    actuators, thermal = cal.actuators, cal.thermal

    def drive(lengths: FloatArray) -> FloatArray:
        return command_at(actuators, thermal, lengths, temperature_c)

    what = "nominal geometry" if actuators.is_identity and thermal is None else "calibrated model"
    temp = "" if temperature_c is None else f", at {temperature_c:g} deg C"
    p, r, lengths = _home(Kinematics(cal.geometry))
    return ControllerModel(cal.geometry, drive, p, r, f"{cal.geometry.name} ({what}{temp})", lengths)


def controller_model_from_as_built(cell: AsBuiltCell, temperature_c: float | None = None) -> ControllerModel:
    """An as-built cell as the controller's model (what a perfect calibration would give): its true joint
    centres, and drive(L) its actuators' commanded length for L (every error term, tabulated) at
    `temperature_c` (deg C; None: the cell's reference temperature)."""
    errors, thermal = cell.actuator_errors, cell.thermal
    factor = 1.0 if thermal is None or temperature_c is None else 1.0 + thermal.expansion * (temperature_c - thermal.reference)

    def drive(lengths: FloatArray) -> FloatArray:
        return errors.commanded_from_real(np.asarray(lengths) / factor)

    temp = "" if temperature_c is None else f", at {temperature_c:g} deg C"
    p, r, lengths = _home(Kinematics(cell.true))
    return ControllerModel(cell.true, drive, p, r, f"{cell.true.name} (as-built cell{temp})", lengths)
