"""Issue 26 §3: the written LinuxCNC configuration, checked in LinuxCNC itself (not our code). LinuxCNC
starts on a configuration written by `hexapod controller-config linuxcnc`, homes, and moves to random
workspace poses as MDI world moves; LinuxCNC's joints, its drive commands (motor-pos-cmd) and its world
position are compared with an oracle written here: a plain loop of |p + R b_i - a_i| over the model file's
numbers, and the correction's closed form. One LinuxCNC at a time: the tests run one after another."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import CONFIG, rz_ry_rx
from hexapod_ros.linuxcnc.process import LinuxCnc, LinuxCncError, available

pytestmark = [pytest.mark.node, pytest.mark.skipif(bool(available()), reason=f"LinuxCNC: {available()}")]

N_POSES = 50
#: the test cell's speed limits (SI; the configuration takes them from the cell parameters file): fast, so
#: that 50 moves take seconds (the drives are simulated)
FAST_LIMITS = {"leg_velocity": 20.0, "leg_acceleration": 1000.0, "linear_velocity": 10.0, "linear_acceleration": 500.0,
               "angular_velocity": 20.0, "angular_acceleration": 1000.0}



def _legs(base: np.ndarray, platform: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Geometric leg lengths (6,), mm, of a pose X Y Z (mm) A B C (deg): a plain loop."""
    r = rz_ry_rx(*np.radians(pose[3:]))
    return np.array([float(np.linalg.norm(pose[:3] + r @ platform[i] - base[i])) for i in range(6)])


def _model_file_numbers(path: Path) -> dict[str, Any]:
    """The model file read as plain YAML (mm): joints, stroke, corrections, thermal."""
    d = yaml.safe_load(path.read_text())
    legs = [f"leg_{i + 1}" for i in range(6)]
    out: dict[str, Any] = {
        "base": np.array([d["base_joints"][n] for n in legs], dtype=float),
        "platform": np.array([d["platform_joints"][n] for n in legs], dtype=float),
        "min": float(d["leg_length"]["min"]), "max": float(d["leg_length"]["max"]),
        "offset": np.zeros(6), "gain": np.zeros(6), "expansion": 0.0, "reference": 20.0}
    if "actuator_corrections" in d:
        out["offset"] = np.array([d["actuator_corrections"]["offset"][n] for n in legs], dtype=float)
        out["gain"] = np.array([d["actuator_corrections"]["gain"][n] for n in legs], dtype=float)
    if "thermal_compensation" in d:
        out["expansion"] = float(d["thermal_compensation"]["expansion_per_kelvin"])
        out["reference"] = float(d["thermal_compensation"]["reference_c"])
    return out


def _calibrated_file(tmp: Path, thermal: bool) -> Path:
    """A calibrated model as `hexapod calibrate` writes them: the nominal joints moved by up to 2 mm, offsets
    of millimetres, gains of 1e-3 (and a thermal compensation section)."""
    d = yaml.safe_load((CONFIG / "moog_5000e.yaml").read_text())
    rng = np.random.default_rng(26)
    legs = [f"leg_{i + 1}" for i in range(6)]
    for key in ("base_joints", "platform_joints"):
        for n in legs:
            d[key][n] = [float(round(v + rng.uniform(-2.0, 2.0), 6)) for v in d[key][n]]
    d["name"] = "5000E calibrated (test)"
    d["actuator_corrections"] = {"model": "real = offset + (1 + gain) * commanded",
                                 "offset": {n: float(round(rng.uniform(-8.0, 8.0), 6)) for n in legs},
                                 "gain": {n: float(rng.uniform(-3e-3, 3e-3)) for n in legs}}
    if thermal:
        d["thermal_compensation"] = {"expansion_per_kelvin": 11.7e-6, "reference_c": 20.0}
    path = tmp / ("calibrated_thermal.yaml" if thermal else "calibrated.yaml")
    path.write_text("# UNITS: lengths in mm\n" + yaml.safe_dump(d, sort_keys=False))
    return path


def _random_poses(m: dict[str, Any], home: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n poses (n, 6) mm/deg around home, every leg at least 5 mm inside the stroke (the oracle's lengths)."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        pose = home + np.concatenate([rng.uniform(-120, 120, 2), rng.uniform(-100, 100, 1), rng.uniform(-6, 6, 3)])
        lengths = _legs(m["base"], m["platform"], pose)
        if np.all(lengths > m["min"] + 5.0) and np.all(lengths < m["max"] - 5.0):
            out.append(pose)
    return np.array(out)


def _feedback_settled(lc: LinuxCnc, timeout: float = 5.0) -> None:
    """Until the joints' feedback has reached their commands (the simulated drives follow a servo period or more
    behind; 'in position' allows LinuxCNC's in-position band, and a loaded machine once read 16 um of it: suite run
    I), then one status poll: what the test compares is where the machine came to rest."""
    end = time.monotonic() + timeout
    while True:
        lc.stat.poll()
        gap = max(abs(j["input"] - j["output"]) for j in lc.stat.joint[:6])
        if gap < 1e-7 or time.monotonic() > end:
            return
        time.sleep(0.005)


@pytest.mark.parametrize("case", ["nominal", "calibrated", "calibrated_at_27.5C"])
def test_linuxcnc_reaches_the_models_joint_lengths_drive_commands_and_poses(tmp_path: Path, case: str) -> None:
    model = {"nominal": CONFIG / "moog_5000e.yaml", "calibrated": _calibrated_file(tmp_path, False),
             "calibrated_at_27.5C": _calibrated_file(tmp_path, True)}[case]
    temperature = 27.5 if case.endswith("C") else None
    params = tmp_path / "cell.yaml"
    params.write_text(yaml.safe_dump({"/**/trajectory_planner": {"ros__parameters": FAST_LIMITS}}))
    out = tmp_path / "lcnc"
    cmd = [sys.executable, "-m", "hexapod_ros.cli", "controller-config", "linuxcnc", "--model", str(model),
           "--params-file", str(params), "--out", str(out)]
    if temperature is not None:
        cmd += ["--temperature-c", str(temperature)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr

    m = _model_file_numbers(model)
    factor = 1.0 + m["expansion"] * ((temperature if temperature is not None else m["reference"]) - m["reference"])

    def drive(lengths: np.ndarray) -> np.ndarray:  # the correction's closed form (the model file's comment)
        return (lengths / factor - m["offset"]) / (1.0 + m["gain"])

    with LinuxCnc(out / "hexapod.ini", tmp_path / "log") as lc:
        lc.power_on_and_home()
        lc.stat.poll()
        home = np.array(lc.stat.actual_position[:6])
        poses = _random_poses(m, home, N_POSES, seed={"nominal": 1, "calibrated": 2}.get(case, 3))
        errs: dict[str, list[float]] = {"joint": [], "motor": [], "xyz": [], "abc": []}
        for pose in poses:
            x, y, z, a, b, c = pose
            lc.mdi(f"G21 G90 G1 X{x:.6f} Y{y:.6f} Z{z:.6f} A{a:.9f} B{b:.9f} C{c:.9f} F100000", target=pose)
            _feedback_settled(lc)
            lengths = _legs(m["base"], m["platform"], pose)
            joints_fb = np.array([j["input"] for j in lc.stat.joint[:6]])
            joints_cmd = np.array([j["output"] for j in lc.stat.joint[:6]])
            motor = np.array([lc.pin(f"joint.{i}.motor-pos-cmd") for i in range(6)])
            world = np.array(lc.stat.actual_position[:6])
            errs["joint"].append(float(max(np.abs(joints_fb - lengths).max(), np.abs(joints_cmd - lengths).max())))
            errs["motor"].append(float(np.abs(motor - drive(lengths)).max()))
            errs["xyz"].append(float(np.abs(world[:3] - pose[:3]).max()))
            errs["abc"].append(float(np.abs(world[3:] - pose[3:]).max()))
        # LinuxCNC enforces the stroke itself: a pose with a leg beyond it is refused before anything moves
        before = np.array([j["output"] for j in lc.stat.joint[:6]])
        beyond = home + np.array([0.0, 0.0, 330.0, 0.0, 0.0, 0.0])
        assert _legs(m["base"], m["platform"], beyond).max() > m["max"] + 1.0
        with pytest.raises(LinuxCncError, match=r"exceed joint \d's positive limit"):
            lc.mdi(f"G1 X{beyond[0]:.6f} Y{beyond[1]:.6f} Z{beyond[2]:.6f} A0 B0 C0 F100000", timeout=20.0)
        lc.stat.poll()
        assert np.array_equal(np.array([j["output"] for j in lc.stat.joint[:6]]), before)
    worst = {k: max(v) for k, v in errs.items()}
    print(f"{case}: worst joint {worst['joint'] * 1e3:.4f} um, motor-pos-cmd {worst['motor'] * 1e3:.4f} um, "
          f"world {worst['xyz'] * 1e3:.4f} um, {worst['abc']:.2e} deg over {N_POSES} poses; LinuxCNC up in "
          f"{lc.started_in:.1f} s")
    assert worst["joint"] < 1e-3, errs["joint"]  # mm: 1 um
    assert worst["motor"] < 1e-3, errs["motor"]
    assert worst["xyz"] < 1e-3 and worst["abc"] < 1e-5, (errs["xyz"], errs["abc"])
    if case != "nominal":  # the corrections are there: the drive lengths are not the geometric ones
        assert float(np.abs(drive(lengths) - lengths).max()) > 1.0


def _driver_linuxcnc(tmp_path: Path) -> Path:
    out = tmp_path / "driver"
    res = subprocess.run([sys.executable, "-m", "hexapod_ros.cli", "controller-config", "linuxcnc-driver", "--out",
                          str(out), "--json"], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    return out / "hexapod.ini"


def _stream_setup(lc: Any) -> tuple[Any, Any, np.ndarray, np.ndarray]:
    """LinuxCNC on, MDI; the stream and sampler.0 opened as the driver opens them; (stream, sampler, base (6,)
    m, the offsets' counts now (6,))."""
    import hal

    from hexapod_ros.core.controller.linuxcnc_driver_config import SAMPLE_CFG, STREAM_CFG

    lc.power_on_and_home()
    lc.command.mode(lc.lcnc.MODE_MDI)
    lc.command.wait_complete()
    lc.stat.poll()
    base = np.array([lc.stat.position[i] for i in (0, 1, 2, 6, 7, 8)]) * 1e-3
    comp = lc._hal_component
    stream = hal.stream(comp, hal.streamer_base, STREAM_CFG)
    sampler = hal.stream(comp, hal.sampler_base, SAMPLE_CFG)
    c0 = np.array([int(lc.pin(f"axis.{c}.eoffset-counts")) for c in "xyzuvw"], dtype=np.int64)
    while sampler.readable:  # what it recorded (and, full, stopped recording) before the stream starts
        sampler.read()
    return stream, sampler, base, c0


def _run_stream(lc: Any, stream: Any, sampler: Any, counts: np.ndarray, settle_rows: int, rearm_at: int = 20,
                rearm: bool = True) -> np.ndarray:
    """Write every sample of counts (n, 6) with indices 1..n, re-arming the stream guard (its latch was set by
    the empty FIFO before) once `rearm_at` samples are in (the first ones hold the start); read sampler.0 until
    `settle_rows` rows after the last sample. Returns its rows (m, 13)."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import STALL_REARM_PIN

    rows: list[Any] = []
    k, armed, n = 0, not rearm, counts.shape[0]
    last_row = None
    while last_row is None or len(rows) < last_row + settle_rows:
        while k < n and stream.writable:
            stream.write((*(float(c) for c in counts[k]), k + 1))
            k += 1
        if not armed and k >= rearm_at:
            lc.hal.set_p(STALL_REARM_PIN, "1")
            time.sleep(0.004)
            lc.hal.set_p(STALL_REARM_PIN, "0")
            armed = True
        while sampler.readable:
            rows.append(sampler.read())
            if last_row is None and int(rows[-1][12]) == n:
                last_row = len(rows)
        time.sleep(0.001)
    return np.array(rows, dtype=np.float64)


def test_the_driver_stream_is_commanded_sample_for_sample_by_linuxcnc(tmp_path: Path) -> None:
    """Issue 27: the driver configuration's stream, checked in LinuxCNC. Random smooth leg motions (six legs,
    each its own amplitude and period, up to 0.12 m/s) are written through the streamer exactly as
    joint_driver_linuxcnc writes them (STREAM_DELAY_PERIODS early, follower_lead ahead); LinuxCNC's sampler
    shows, period by period, motor-pos-cmd equal to the sample emitted STREAM_DELAY_PERIODS before, within
    0.5 um moving and 0.1 um at rest: the oracle is the sample sequence itself, from a closed form here. The
    stream guard passes every sample unchanged while the stream flows (issue 36)."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import STALL_STATE_PIN, STREAM_DELAY_PERIODS, follower_lead
    from hexapod_ros.linuxcnc.connection import counts_of

    rng = np.random.default_rng(27)
    n = 2500
    t = np.arange(n) * 1e-3
    amp = rng.uniform(0.002, 0.008, 6)  # m
    period = rng.uniform(0.6, 1.5, 6)  # s
    w = 2 * np.pi / period
    # a smooth window (continuous acceleration, as the planner's jerk-limited profiles): at rest at both ends
    ramp = (0.5 - 0.5 * np.cos(np.pi * np.clip(t / 0.4, 0, 1))) * (0.5 - 0.5 * np.cos(np.pi * np.clip((2.0 - t) / 0.4, 0, 1)))
    x_rel = amp * np.sin(w * t[:, None]) * ramp[:, None] ** 2  # (n, 6) m
    v = np.gradient(x_rel, 1e-3, axis=0)
    assert np.abs(v).max() < 0.12
    with LinuxCnc(_driver_linuxcnc(tmp_path), tmp_path / "log") as lc:
        stream, sampler, base, c0 = _stream_setup(lc)
        assert lc.pin(STALL_STATE_PIN) == 1.0  # the empty FIFO set the guard's latch: it holds until re-armed
        counts = counts_of(base + x_rel + follower_lead(v), base, c0)
        r = _run_stream(lc, stream, sampler, counts, 200)
        del stream, sampler
        lc.check_errors()
    idx = r[:, 12].astype(np.int64)
    cmd = r[:, :6] * 1e-3
    fb = r[:, 6:12] * 1e-3
    src = np.concatenate([np.zeros(STREAM_DELAY_PERIODS, dtype=np.int64), idx[:-STREAM_DELAY_PERIODS]])
    ok = (src >= 25) & (src <= n)  # from after the re-arming (the first samples hold the start)
    assert ok.sum() > n - 40
    err = cmd[ok] - (base + x_rel[src[ok] - 1])
    e = np.abs(err).max(axis=1)
    k = int(np.argmax(e))
    sk = src[ok][k] - 1
    assert e.max() < 0.5e-6, (e.max(), sk, v[sk - 3 : sk + 3].tolist(), np.sort(e)[-20:].tolist())
    assert np.abs(cmd[ok][-50:] - (base + x_rel[-1])).max() < 0.1e-6  # at rest: within the planner's dead band
    # the simulated drives follow in the same period; their encoders read to 0.5 um
    assert np.abs(fb[ok] - cmd[ok]).max() <= 0.25e-6 + 1e-12
    assert np.abs(fb[ok] - cmd[ok]).max() > 0.1e-6  # quantised: not the command itself


@pytest.mark.parametrize("speed", [0.004, 0.043, 0.2])
def test_a_stream_that_runs_dry_mid_motion_is_stopped_in_linuxcnc_within_the_leg_acceleration(
        tmp_path: Path, speed: float) -> None:
    """Issue 36 §1.3: the bridge stalls (here: the samples simply end) while the legs move at `speed` (m/s, the
    fastest leg; each leg its own share and sign). LinuxCNC's stream guard brings every leg to rest in its own
    servo thread: the acceleration of the drive commands (sampler.0, period by period) never beyond the
    stall deceleration (0.5 m/s^2, the cell's leg acceleration; 2nd differences of 1 ms samples), no speed-up,
    no reversal, the stop distance v^2 / 2a (at the guard's share of a) plus its margin and the detection delay; then it holds,
    and samples written later are not followed until the guard is re-armed. Before the end the stream is
    followed within 0.5 um (the guard passes it unchanged)."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import (
        STALL_MARGIN_PERIODS,
        STALL_SHARE,
        STALL_STATE_PIN,
        STREAM_DELAY_PERIODS,
        follower_lead,
    )
    from hexapod_ros.linuxcnc.connection import counts_of

    a_stall, dt = 0.5, 1e-3
    share = np.array([1.0, -1.0, 0.5, -0.5, 0.8, -0.2])
    n_ramp = int(speed / 0.4 / dt) + 1  # up at 0.4 m/s^2, then cruise 300 ms, then nothing more
    t = np.arange(n_ramp + 300 + 30) * dt
    vel = np.clip(0.4 * (t - 0.030), 0.0, speed)  # 30 ms at rest first (held while the guard re-arms)
    x_rel = (np.cumsum(vel) * dt)[:, None] * share[None, :]
    v = vel[:, None] * share[None, :]
    with LinuxCnc(_driver_linuxcnc(tmp_path), tmp_path / "log") as lc:
        stream, sampler, base, c0 = _stream_setup(lc)
        counts = counts_of(base + x_rel + follower_lead(v), base, c0)
        r = _run_stream(lc, stream, sampler, counts, 1500)
        assert lc.pin(STALL_STATE_PIN) == 1.0  # latched by the dry FIFO
        held = np.array([lc.pin(f"joint.{i}.motor-pos-cmd") for i in range(6)])
        # more samples now (a bridge waking up): not followed, the legs stay where the guard stopped them
        more = counts_of(base + x_rel[-1] + np.outer(np.arange(1, 201) * dt, v[-1]), base, c0)
        r2 = _run_stream(lc, stream, sampler, more, 100, rearm=False)
        del stream, sampler
        lc.check_errors()
    assert np.abs(r2[:, :6] * 1e-3 - held * 1e-3).max() < 1e-9
    idx = r[:, 12].astype(np.int64)
    cmd = r[:, :6] * 1e-3
    end = int(np.flatnonzero(idx == counts.shape[0])[0])  # the period the last sample was emitted
    # followed exactly before the end
    src = np.concatenate([np.zeros(STREAM_DELAY_PERIODS, dtype=np.int64), idx[:-STREAM_DELAY_PERIODS]])
    ok = (src >= 40) & (np.arange(len(idx)) < end + STREAM_DELAY_PERIODS)
    assert np.abs(cmd[ok] - (base + x_rel[src[ok] - 1])).max() < 0.5e-6
    after = cmd[end - 5 :]
    vel_cmd = np.diff(after, axis=0) / dt
    acc = np.diff(vel_cmd, axis=0) / dt
    assert np.abs(acc).max() <= a_stall, np.abs(acc).max(axis=0)  # the cell's leg acceleration, strictly
    v0 = speed * share
    s = np.sign(share)
    assert (s * vel_cmd).max(axis=0).max() <= speed * 1.001 + 1e-6  # never faster than at the end of the stream
    progress = s * (after - after[0])
    back = (np.maximum.accumulate(progress, axis=0) - progress).max()
    assert back < 0.5e-6, back  # never back from where a leg got (limit3's landing: a fraction of an encoder count)
    assert np.abs(vel_cmd[-100:]).max() < 1e-6  # at rest
    travel = s * (after[-1] - after[0])
    shortest = v0**2 / (2 * STALL_SHARE * a_stall)
    longest = shortest + np.abs(v0) * dt * (STALL_MARGIN_PERIODS + STREAM_DELAY_PERIODS + 8)
    assert np.all(travel >= shortest * 0.98) and np.all(travel <= longest), (travel, shortest, longest)
    print(f"{speed * 1e3:.0f} mm/s: largest drive acceleration {np.abs(acc).max():.3f} m/s^2, travel after the last "
          f"sample {travel.max() * 1e3:.3f} mm (v^2/2a {shortest.max() * 1e3:.3f} mm)")


def test_a_second_linuxcnc_cell_is_refused_at_once_and_ctrl_c_ends_its_wait(tmp_path: Path) -> None:
    """Issue 36 §1.5: with a LinuxCNC run on this machine, `hexapod cell --controller linuxcnc` refuses at once
    (exit 2) naming the run that has it (pid, INI); with --wait-for-linuxcnc it waits, and Ctrl-C ends the wait
    within a second (exit 130), no traceback."""
    import os
    import signal

    from conftest import VENV_BIN

    env = dict(os.environ, HEXAPOD_LOG_DIR=str(tmp_path / "cells"))
    ini = _driver_linuxcnc(tmp_path)
    with LinuxCnc(ini, tmp_path / "log"):
        t0 = time.monotonic()
        done = subprocess.run([str(VENV_BIN / "hexapod"), "cell", "--controller", "linuxcnc", "--duration", "5"],
                              capture_output=True, text=True, timeout=60, env=env)
        took = time.monotonic() - t0
        assert done.returncode == 2, done.stdout + done.stderr
        assert f"LinuxCNC is in use by pid {os.getpid()} ({ini.resolve()})" in done.stderr, done.stderr
        assert "Traceback" not in done.stderr + done.stdout
        assert took < 15.0, took  # at once: the command's own start-up, no wait (it waited 121.5 s)
        proc = subprocess.Popen([str(VENV_BIN / "hexapod"), "cell", "--controller", "linuxcnc", "--duration", "5",
                                 "--wait-for-linuxcnc", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=env, start_new_session=True)
        time.sleep(6.0)  # well into its wait (the imports take a few seconds on a slow machine)
        assert proc.poll() is None, proc.communicate()
        t1 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        stopped_in = time.monotonic() - t1
        assert proc.returncode == 130, out + err
        assert stopped_in < 1.0, stopped_in
        assert "interrupted while starting" in err and "Traceback" not in out + err, out + err
