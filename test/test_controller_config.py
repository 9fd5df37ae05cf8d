"""Issue 26 §2: the LinuxCNC configuration's contents, checked without LinuxCNC (test_linuxcnc_machine runs
it). The oracles: LinuxCNC's own rule for a joint's drive command, motor-pos-cmd = position + comp(position)
+ motor-offset with comp interpolated in the COMP_FILE and motor-offset = -HOME_OFFSET after an absolute-
encoder homing (motion/control.c, homing.c), applied to the written files' text; the model file's numbers;
rotations composed from elementary ones."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIG, rz_ry_rx
from hexapod_ros.core.controller.linuxcnc_config import (
    COMP_TOLERANCE,
    MAX_COMP_ENTRIES,
    MotionLimits,
    controller_model_from_as_built,
    controller_model_from_calibrated,
    linuxcnc_config,
)
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.calibrated_model import load_calibrated
from hexapod_ros.core.model.orientation import matrix_to_rpy, rpy_to_matrix

LIMITS = MotionLimits(0.1, 0.5, 0.05, 0.25, 0.1, 0.5)  # config/cell.yaml's planner limits



angles = st.floats(-3.1, 3.1)


@settings(max_examples=200, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_roll_pitch_yaw_are_genhexkins_abc(a: float, b: float, c: float) -> None:
    """R = Rz(C) Ry(B) Rx(A) (posemath's pmRpyMatConvert), and matrix_to_rpy inverts it."""
    r = rpy_to_matrix(a, b, c)[0]
    assert np.allclose(r, rz_ry_rx(a, b, c), atol=1e-14)
    back = np.array([v[0] for v in matrix_to_rpy(r[None])])
    assert np.allclose(rpy_to_matrix(*back)[0], r, atol=1e-12)
    assert np.allclose(back, [a, b, c], atol=1e-9)


def _ini(text: str) -> dict[str, dict[str, list[str]]]:
    """LinuxCNC's INI as sections of key -> values (a key may repeat, as HALFILE)."""
    out: dict[str, dict[str, list[str]]] = {}
    sec = ""
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            sec = line.strip("[]")
            out.setdefault(sec, {})
            continue
        k, v = (s.strip() for s in line.split("=", 1))
        out[sec].setdefault(k, []).append(v)
    return out


def _motor_pos_cmd(files: dict[str, str], joint: int, position_mm: np.ndarray) -> np.ndarray:
    """LinuxCNC's drive command at joint positions (mm): position + interpolated comp - HOME_OFFSET."""
    ini = _ini(files["hexapod.ini"])[f"JOINT_{joint}"]
    assert ini["COMP_FILE_TYPE"] == ["1"] and ini["HOME_ABSOLUTE_ENCODER"] == ["2"]
    table = np.array([[float(x) for x in ln.split()] for ln in files[ini["COMP_FILE"][0]].splitlines()])
    assert table.shape[1] == 3 and np.all(np.diff(table[:, 0]) > 0) and len(table) <= MAX_COMP_ENTRIES
    assert np.array_equal(table[:, 1], table[:, 2])  # the same trim in both directions (no backlash model)
    return position_mm + np.interp(position_mm, table[:, 0], table[:, 1]) - float(ini["HOME_OFFSET"][0])


def _calibrated(tmp: Path, thermal: bool) -> Path:
    d = yaml.safe_load((CONFIG / "moog_5000e.yaml").read_text())
    legs = [f"leg_{i + 1}" for i in range(6)]
    d["actuator_corrections"] = {"offset": dict(zip(legs, [2.1, -1.5, 0.8, 1.9, -4.0, 0.6], strict=True)),
                                 "gain": dict(zip(legs, [1.2e-3, -2e-3, 5e-4, 3.1e-3, -3.6e-3, -2.4e-3], strict=True))}
    if thermal:
        d["thermal_compensation"] = {"expansion_per_kelvin": 11.7e-6, "reference_c": 20.0}
    p = tmp / "cal.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


@pytest.mark.parametrize("temperature", [None, 31.0])
def test_every_joints_drive_command_is_the_models_correction(tmp_path: Path, temperature: float | None) -> None:
    path = _calibrated(tmp_path, thermal=temperature is not None)
    d = yaml.safe_load(path.read_text())
    model = controller_model_from_calibrated(load_calibrated(path), temperature)
    files = linuxcnc_config(model, LIMITS).files
    factor = 1.0 if temperature is None else 1.0 + 11.7e-6 * (temperature - 20.0)
    rng = np.random.default_rng(7)
    for i in range(6):
        off, gain = d["actuator_corrections"]["offset"][f"leg_{i + 1}"], d["actuator_corrections"]["gain"][f"leg_{i + 1}"]
        lengths = rng.uniform(1143.0, 1651.0, 200)
        expected = (lengths / factor - off) / (1.0 + gain)  # the model file's closed form, mm
        assert np.abs(_motor_pos_cmd(files, i, lengths) - expected).max() < 1e-6  # mm: 1 nm
        assert len(files[f"comp_leg_{i + 1}.tbl"].splitlines()) == 3  # a linear correction: its two ends and home


@pytest.mark.parametrize("case", ["calibrated", "calibrated_at_31C", "lead_screw"])
def test_the_compensation_is_zero_at_home_where_the_absolute_encoders_home(tmp_path: Path, case: str) -> None:
    """Issue 36 §3 (a table and HOME_OFFSET shifted together passed every test: the same drive command everywhere):
    LinuxCNC homes each joint from its absolute encoder at HOME, where the position must be the leg's with no
    correction left to interpolate. So comp(HOME) = 0 in every joint's table (to a nanometre), HOME_OFFSET is
    HOME - drive(HOME), and the drive command at HOME is the model's drive length there."""
    if case == "lead_screw":
        cell = load_as_built(CONFIG / "as_built_sim.yaml")
        errs = dataclasses.replace(cell.actuator_errors, amplitude=np.full(6, 20e-6), period=np.full(6, 0.1),
                                   phase=np.linspace(0, 2, 6))
        model = controller_model_from_as_built(dataclasses.replace(cell, actuator_errors=errs))
    else:
        model = controller_model_from_calibrated(load_calibrated(_calibrated(tmp_path, case != "calibrated")),
                                                 31.0 if case.endswith("C") else None)
    files = linuxcnc_config(model, LIMITS).files
    drive_home = np.asarray(model.drive(model.home_lengths[None]))[0] * 1e3  # mm
    for i in range(6):
        ini = _ini(files["hexapod.ini"])[f"JOINT_{i}"]
        home = float(ini["HOME"][0])
        assert home == pytest.approx(model.home_lengths[i] * 1e3, abs=1e-6)
        table = np.array([[float(x) for x in ln.split()] for ln in files[ini["COMP_FILE"][0]].splitlines()])
        assert abs(float(np.interp(home, table[:, 0], table[:, 1]))) < 1e-6, (i, np.interp(home, table[:, 0], table[:, 1]))
        assert float(ini["HOME_OFFSET"][0]) == pytest.approx(home - drive_home[i], abs=1e-6)
        assert float(_motor_pos_cmd(files, i, np.array([home]))[0]) == pytest.approx(drive_home[i], abs=1e-6)


def test_an_as_built_lead_screw_error_is_tabulated_within_the_tolerance(tmp_path: Path) -> None:
    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    errs = dataclasses.replace(cell.actuator_errors, amplitude=np.full(6, 20e-6), period=np.full(6, 0.1),
                               phase=np.linspace(0, 2, 6))
    cell = dataclasses.replace(cell, actuator_errors=errs)
    files = linuxcnc_config(controller_model_from_as_built(cell), LIMITS).files
    rng = np.random.default_rng(8)
    for i in range(6):
        lengths = rng.uniform(cell.true.stroke_min[i], cell.true.stroke_max[i], 500)
        # oracle: bisection of real(commanded) = L on the error model's formula, written here
        lo, hi = lengths - 0.05, lengths + 0.05
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            real = errs.offset[i] + (1 + errs.gain[i]) * mid + errs.amplitude[i] * np.sin(
                2 * np.pi * mid / errs.period[i] + errs.phase[i])
            lo, hi = np.where(real < lengths, mid, lo), np.where(real < lengths, hi, mid)
        got = _motor_pos_cmd(files, i, lengths * 1e3) * 1e-3
        assert np.abs(got - 0.5 * (lo + hi)).max() < 2 * COMP_TOLERANCE
        assert 2 < len(files[f"comp_leg_{i + 1}.tbl"].splitlines()) <= MAX_COMP_ENTRIES
    # a periodic error too fine for 256 entries is refused, saying so
    fine = dataclasses.replace(cell, actuator_errors=dataclasses.replace(errs, period=np.full(6, 0.004),
                                                                          amplitude=np.full(6, 50e-6)))
    with pytest.raises(ConfigurationError, match="256 compensation entries"):
        linuxcnc_config(controller_model_from_as_built(fine), LIMITS)


def test_the_ini_holds_the_models_stroke_speeds_kinematics_and_homing() -> None:
    cal = load_calibrated(CONFIG / "moog_5000e.yaml")
    files = linuxcnc_config(controller_model_from_calibrated(cal), LIMITS).files
    ini = _ini(files["hexapod.ini"])
    assert ini["EMCMOT"]["SERVO_PERIOD"] == ["1000000"] and ini["KINS"]["KINEMATICS"] == ["genhexkins"]
    assert ini["TRAJ"]["LINEAR_UNITS"] == ["mm"] and ini["TRAJ"]["COORDINATES"] == ["X Y Z A B C"]
    assert float(ini["TRAJ"]["MAX_LINEAR_VELOCITY"][0]) == pytest.approx(50.0)  # mm/s
    assert float(ini["TRAJ"]["MAX_ANGULAR_VELOCITY"][0]) == pytest.approx(math.degrees(0.1))
    assert ini["DISPLAY"]["DISPLAY"] == ["./hexapod_headless_display"] and "hexapod_headless_display" in files
    assert ini["HAL"]["HALFILE"] == ["core.hal", "kinematics.hal", "drives_sim.hal"]
    for i in range(6):
        j = ini[f"JOINT_{i}"]
        assert float(j["MIN_LIMIT"][0]) == pytest.approx(1143.0) and float(j["MAX_LIMIT"][0]) == pytest.approx(1651.0)
        assert float(j["MAX_VELOCITY"][0]) == pytest.approx(100.0) and float(j["MAX_ACCELERATION"][0]) == pytest.approx(500.0)
        assert j["HOME_SEARCH_VEL"] == ["0"] and j["HOME_LATCH_VEL"] == ["0"]
    setp = {ln.split()[1]: float(ln.split()[2]) for ln in files["kinematics.hal"].splitlines() if ln.startswith("setp")}
    nominal = yaml.safe_load((CONFIG / "moog_5000e.yaml").read_text())
    for i in range(6):
        for c, k in zip("xyz", range(3), strict=True):
            assert setp[f"genhexkins.base.{i}.{c}"] == pytest.approx(nominal["base_joints"][f"leg_{i + 1}"][k], abs=1e-9)
            assert setp[f"genhexkins.platform.{i}.{c}"] == pytest.approx(nominal["platform_joints"][f"leg_{i + 1}"][k], abs=1e-9)
    # the tool offset never moves the kinematic model's joint centres
    assert "tooloffset" not in files["core.hal"] + files["kinematics.hal"]
    shown = linuxcnc_config(controller_model_from_calibrated(cal), LIMITS, display="axis").files
    assert _ini(shown["hexapod.ini"])["DISPLAY"]["DISPLAY"] == ["axis"] and "hexapod_headless_display" not in shown


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hexapod_ros.cli", "controller-config", "linuxcnc", *args],
                          capture_output=True, text=True, timeout=120)


def test_the_cli_refuses_bad_input_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each refusal through the CLI's own entry point (in-process: the same parsing and the same one-line report);
    one of them, and the writes, through a real process."""
    from hexapod_ros.cli.app import main

    out = str(tmp_path / "cfg")
    cases = [
        (["--model", str(CONFIG / "moog_5000e.yaml"), "--as-built", str(CONFIG / "as_built_sim.yaml")], "not both"),
        (["--temperature-c", "25"], "no thermal_compensation"),
        (["--temperature-c", "nan"], "finite"),
        (["--model", str(tmp_path / "missing.yaml")], "missing.yaml"),
        (["--params-file", str(CONFIG / "moog_5000e.yaml")], "trajectory_planner"),
        (["--display", "axis; rm -rf /"], "display"),
    ]
    for extra, needle in cases:
        code = main(["controller-config", "linuxcnc", *extra, "--out", out])
        err = capsys.readouterr().err
        assert code == 2, (extra, err)
        assert needle in err and len(err.strip().splitlines()) == 1, (extra, err)
    done = _cli(*cases[-1][0], "--out", out)
    assert done.returncode == 2 and cases[-1][1] in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert "Traceback" not in done.stderr
    assert _cli("--out", out).returncode == 0
    again = _cli("--out", out)
    assert again.returncode == 2 and "--force" in again.stderr
    assert _cli("--out", out, "--force").returncode == 0


# ---------------------------------------------------------------- LinuxCNC as the joint driver (issue 27)


def _ini_sections(text: str) -> dict[str, dict[str, list[str]]]:
    out: dict[str, dict[str, list[str]]] = {}
    sec = ""
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line.startswith("["):
            sec = line.strip("[]")
            out.setdefault(sec, {})
        elif "=" in line:
            k, v = (p.strip() for p in line.split("=", 1))
            out[sec].setdefault(k, []).append(v)
    return out


def test_the_driver_configuration_streams_the_stroke_in_controller_units() -> None:
    """The driver configuration read as LinuxCNC reads it: identity kinematics on six linear coordinates,
    each joint's and axis's limits the model's stroke in mm, the stream into the external offsets at 1 nm a
    count, the sampler last in the thread (after the drives), the encoders' resolution in their HAL."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import (
        EOFFSET_SCALE_MM,
        STALL_SHARE,
        DriverLimits,
        linuxcnc_driver_config,
    )
    from hexapod_ros.core.errors import ConfigurationError
    from hexapod_ros.core.model.geometry import load_geometry

    d = yaml.safe_load((CONFIG / "moog_5000e.yaml").read_text())
    lo, hi = float(d["leg_length"]["min"]), float(d["leg_length"]["max"])  # mm, the file's own numbers
    cfg = linuxcnc_driver_config(load_geometry(CONFIG / "moog_5000e.yaml"))
    ini = _ini_sections(cfg.files["hexapod.ini"])
    assert ini["KINS"]["KINEMATICS"] == ["trivkins coordinates=XYZUVW"] and ini["KINS"]["JOINTS"] == ["6"]
    assert ini["HAL"]["HALFILE"] == ["core.hal", "stream.hal", "drives_sim.hal", "record.hal"]
    for i, letter in enumerate("XYZUVW"):
        for sec in (f"JOINT_{i}", f"AXIS_{letter}"):
            assert float(ini[sec]["MIN_LIMIT"][0]) == pytest.approx(lo) and float(ini[sec]["MAX_LIMIT"][0]) == pytest.approx(hi)
        assert ini[f"JOINT_{i}"]["HOME_ABSOLUTE_ENCODER"] == ["2"] and float(ini[f"JOINT_{i}"]["HOME"][0]) == pytest.approx(
            (lo + hi) / 2)
    stream = cfg.files["stream.hal"]
    assert "loadrt streamer depth=4096 cfg=ffffffs" in stream
    lines = stream.splitlines()
    addf = [ln.split()[1] for ln in lines if ln.startswith("addf ")]
    for i, letter in enumerate("xyzuvw"):
        # each leg's sample goes through its stream guard (the limiter) into the offsets
        assert f"net stream-leg_{i + 1} streamer.0.pin.{i} => hxs{i}-pick.in0" in stream
        assert f"net guard-leg_{i + 1}-target hxs{i}-pick.out => hxs{i}-lim.in" in stream
        assert f"net stream-leg_{i + 1}-counts mux-gen.{i:02d}.out-s32 => axis.{letter}.eoffset-counts" in stream
        assert f"setp axis.{letter}.eoffset-scale {EOFFSET_SCALE_MM:g}" in stream
        # in the thread after the streamer, each computed before what reads it
        order = [f"hxs{i}-{f}" for f in ("vel", "speed", "speedp", "vv", "stop-at", "latch", "vcap", "vlatch", "pick",
                                         "lim")] + [f"mux-gen.{i:02d}"]
        assert [addf.index(f) for f in order] == sorted(addf.index(f) for f in order)
        assert addf.index("streamer.0") < addf.index("hxs-stall") < addf.index(order[0])
    # the latch: set by an empty FIFO or the driver's trip, cleared only by the driver; the limiter loaded while open
    assert "net stream-empty streamer.0.empty => hxs-trip.in0" in stream
    assert "net stream-stall-set hxs-trip.out => hxs-stall.set" in stream
    assert "net stream-flowing => hxs0-lim.load" in stream and "net stream-flowing hxs-stall.out-not" in stream
    a_counts = STALL_SHARE * 0.5 * 1e3 / EOFFSET_SCALE_MM  # the default stall deceleration, m/s^2 -> counts/s^2
    assert f"setp hxs0-lim.maxa {a_counts:.9g}" in stream and f"setp hxs0-stop-at.gain {1 / (2 * a_counts):.9g}" in stream
    assert "addf sampler.0" not in stream and "addf sampler.0 servo-thread" in cfg.files["record.hal"].splitlines()
    # the stall deceleration is the cell's (the planner's leg acceleration, passed by the cell), refused unless > 0
    slow = linuxcnc_driver_config(load_geometry(CONFIG / "moog_5000e.yaml"), DriverLimits(stall_deceleration=0.25))
    assert f"setp hxs3-lim.maxa {STALL_SHARE * 0.25e9:.9g}" in slow.files["stream.hal"]
    assert 0.5 < STALL_SHARE < 1.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigurationError, match="stall_deceleration"):
            DriverLimits(stall_deceleration=bad)
    assert "setp drv0-q.gain0 2000" in cfg.files["drives_sim.hal"]  # 0.5 um a count


def _classic_simple_tp(target: np.ndarray, a: float, dt: float) -> np.ndarray:
    """LinuxCNC's external-offset planner (emc/motion/simple_tp.c, the classic form), one period per target:
    a plain loop over its own rule (velocity that can still stop at the target; a change of at most a dt)."""
    pos, vel, out = float(target[0]), 0.0, np.empty(target.size)
    max_dv = a * dt
    tiny = max_dv * dt * 0.001
    for k, cmd in enumerate(target):
        err = cmd - pos
        if err > tiny:
            req = -max_dv + math.sqrt(2.0 * a * err + max_dv * max_dv)
        elif err < -tiny:
            req = max_dv - math.sqrt(-2.0 * a * err + max_dv * max_dv)
        else:
            req = 0.0
        vel = min(max(req, vel - max_dv), vel + max_dv)
        pos += vel * dt
        out[k] = pos
    return out


@given(st.floats(0.01, 0.15), st.floats(1.0, 2.0))
@settings(max_examples=15, deadline=None)
def test_the_follower_lead_makes_the_offset_planner_command_each_sample(v_peak: float, period: float) -> None:
    """Streamed ahead by follower_lead (v|v| / 2a), the offset planner's output is each sample in its own period
    (STREAM_DELAY_PERIODS is the thread's order), within 0.5 um for leg motions up to 0.15 m/s and 0.94 m/s^2
    (the cell's legs: 0.1 m/s, 0.5 m/s^2); without the lead it lags by v^2 / 2a."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import (
        FOLLOWER_ACCELERATION_MM,
        OFFSET_AV_RATIO,
        follower_lead,
    )

    dt, a = 1e-3, FOLLOWER_ACCELERATION_MM * OFFSET_AV_RATIO * 1e-3  # s, m/s^2
    t = np.arange(0.0, 2 * period, dt)
    x = v_peak * period / (2 * np.pi) * (1 - np.cos(2 * np.pi * t / period))  # peak speed v_peak, from rest
    v = np.gradient(x, dt)
    led = _classic_simple_tp(x + follower_lead(v), a, dt)
    assert np.abs(led - x).max() < 0.5e-6
    plain = _classic_simple_tp(x, a, dt)
    assert np.abs(plain - x).max() > 0.9 * v_peak ** 2 / (2 * a)  # the lag the lead removes


def test_the_drive_state_machine_over_a_controller_streams_its_desired_positions_and_takes_its_faults() -> None:
    """The simulated driver's state machine with the controller's follower in place of its actuators: a homing
    move's samples, one per period, end at mid-stroke; a controller fault holds where the controller stopped
    the legs and names it; enable clears it."""
    from hexapod_ros.core.controller.drive import DriverParams, DriveState, DriveStateMachine
    from hexapod_ros.core.controller.stream_follower import CommandFollower
    from hexapod_ros.core.errors import RequestError

    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    start = cell.nominal.stroke_mid + 0.01
    follower = CommandFollower(start)
    drv = DriveStateMachine(cell, DriverParams(), follower)
    assert drv.enable()[0] and drv.home()[0]
    drv.step_many(1000.0 + 1e-3 * np.arange(1, 3001))
    x, v = follower.take()
    assert x.shape == (3000, 6) and v.shape == (3000, 6)
    assert np.abs(x[-1] - cell.nominal.stroke_mid).max() < 1e-12 and drv.state == DriveState.ENABLED
    assert np.all(np.diff(x[:, 0]) <= 1e-15)  # straight down to mid-stroke, never back
    assert np.abs(np.diff(x, axis=0)).max() <= 0.05 * 1e-3 + 1e-12  # within the homing speed, period by period
    where = cell.nominal.stroke_mid + 0.002
    drv.controller_fault("LinuxCNC: joint 2 (leg_3) following error", where)
    assert drv.state == DriveState.FAULT and "leg_3" in drv.fault
    drv.step_many(1003.0 + 1e-3 * np.arange(1, 11))
    assert np.abs(follower.take()[0] - where).max() == 0.0  # holding where the controller stopped
    assert drv.enable()[0] and drv.state == DriveState.ENABLED and drv.fault == ""
    with pytest.raises(RequestError, match="the controller's"):
        follower.set_gains(object())
