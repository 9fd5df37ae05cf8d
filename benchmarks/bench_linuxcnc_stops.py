"""How fast each of LinuxCNC's stops acts on moving legs (issue 36 §1.6). Prints one JSON object.

LinuxCNC with the driver configuration (simulated drives), switched on and homed; the legs driven through the
sample stream exactly as joint_driver_linuxcnc drives them, at 43 mm/s (the fastest leg; each its own share),
then stopped, 10 times each way:
  estop_nml:        linuxcnc.command().state(STATE_ESTOP), through NML and the task controller;
  machine_off_nml:  linuxcnc.command().state(STATE_OFF), the same way;
  following_error:  leg_6's encoder made to jump past FERROR (1 mm): motion trips in the servo thread;
  guard_trip:       the stream guard tripped by the driver's HAL pin (STALL_TRIP_PIN): the driver's own realtime
                    stop, no NML (a controlled stop at the guard's deceleration);
  stream_dry:       the stream simply ends (a stalled bridge): the guard's stop after the FIFO runs dry;
  stream_dry_accelerating, stream_dry_decelerating: the same while the legs speed up (at 25 mm/s of 43, at the ramp's
                    0.4 m/s^2) and while they slow down to rest: the guard's stop from each phase of a move.
For the guard's stops, where the largest acceleration falls: its period counted from the first period the drive
commands leave the stream's path, and the limiter's own largest step there.
For each: the latency from the command to the first servo period the drive commands react (motor-pos-cmd stops
changing, or for the guard leaves its cruise speed), its median and largest, and the travel of the fastest leg
after the command (mm): to its first held period for the trips, to rest for the guard. The drive commands come
from sampler.1 (every period, with the period's number); the command's period from the period clock read just
before it was sent.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hexapod_ros.core.controller.linuxcnc_driver_config import (  # noqa: E402
    OBSERVER_CFG,
    STALL_REARM_PIN,
    STALL_TRIP_PIN,
    STREAM_CFG,
    follower_lead,
    linuxcnc_driver_config,
)
from hexapod_ros.core.model.geometry import load_geometry  # noqa: E402
from hexapod_ros.linuxcnc.connection import counts_of  # noqa: E402
from hexapod_ros.linuxcnc.process import LinuxCnc, available  # noqa: E402
from hexapod_ros.resources import config_dir  # noqa: E402

SPEED = 0.043  # m/s, the fastest leg (the LINEAR move)
SHARE = np.array([1.0, -1.0, 0.5, -0.5, 0.8, -0.2])
REPEATS = int(os.environ.get("HEXAPOD_BENCH_REPEATS", "10"))
DT = 1e-3


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Rig:
    """One LinuxCNC, its stream and its observer sampler, opened by this process."""

    def __init__(self, lc: LinuxCnc) -> None:
        import hal

        self.lc, self.hal = lc, hal
        comp = lc._hal_component
        self.stream = hal.stream(comp, hal.streamer_base, STREAM_CFG)
        self.obs = hal.stream(comp, hal.sampler_base + 1, OBSERVER_CFG)
        self.index = 0
        self.runs = 0

    def drain(self) -> np.ndarray:
        rows = []
        while self.obs.readable:
            rows.append(self.obs.read())
        return np.array(rows, dtype=np.float64).reshape(-1, 7)

    def on(self) -> tuple[np.ndarray, np.ndarray]:
        lc = self.lc
        lc.power_on_and_home()
        lc.command.mode(lc.lcnc.MODE_MDI)
        lc.command.wait_complete()
        lc.stat.poll()
        base = np.array([lc.stat.position[i] for i in (0, 1, 2, 6, 7, 8)]) * 1e-3
        c0 = np.array([int(lc.pin(f"axis.{c}.eoffset-counts")) for c in "xyzuvw"], dtype=np.int64)
        return base, c0

    def write(self, counts: np.ndarray) -> None:
        for row in counts:
            while not self.stream.writable:
                time.sleep(0.001)
            self.index += 1
            self.stream.write((*(float(c) for c in row), self.index))

    def run(self, case: str) -> dict[str, float]:
        """One stop of `case` from cruise (or from a phase of the ramps); returns latency (s) and travel (m) of the
        fastest leg."""
        lc, hal = self.lc, self.hal
        base, c0 = self.on()
        ramp = int(SPEED / 0.4 / DT)
        vel = np.concatenate([np.zeros(30), np.linspace(0.0, SPEED, ramp), np.full(600, SPEED),
                              np.linspace(SPEED, 0.0, ramp), np.zeros(2000)])
        share = SHARE * (1.0 if self.runs % 2 == 0 else -1.0)  # back and forth: the legs stay within their stroke
        self.runs += 1
        x = (np.cumsum(vel) * DT)[:, None] * share[None, :]
        v = vel[:, None] * share[None, :]
        counts = counts_of(base + x + follower_lead(v), base, c0)
        self.write(counts[:20])
        hal.set_p(STALL_REARM_PIN, "1")
        time.sleep(0.004)
        hal.set_p(STALL_REARM_PIN, "0")
        self.drain()
        k = 20
        end_cruise = 30 + ramp + 600  # 0.6 s of cruise, then the stop
        dry_at = {"stream_dry": end_cruise, "stream_dry_accelerating": 30 + int(ramp * 0.025 / SPEED),
                  "stream_dry_decelerating": end_cruise + int(ramp * (1 - 0.025 / SPEED))}
        t_cmd = 0.0
        while True:  # the driver's way: the FIFO topped up to 100 samples ahead
            depth = int(self.stream.depth)
            n = max(0, min(100 - depth, counts.shape[0] - k))
            if case in dry_at and k + n >= dry_at[case]:
                self.write(counts[k : dry_at[case]])
                break  # the bridge stalls: nothing more is written
            self.write(counts[k : k + n])
            k += n
            if case != "stream_dry" and k - depth >= end_cruise:  # the legs at cruise now: the stop
                t_cmd = lc.pin("hxs-clock.out")
                if case == "estop_nml":
                    lc.command.state(lc.lcnc.STATE_ESTOP)
                elif case == "machine_off_nml":
                    lc.command.state(lc.lcnc.STATE_OFF)
                elif case == "following_error":  # on leg_6 (the slowest): leg_1's command is measured
                    hal.set_p("drv5-fb.in1", "2.0")
                elif case == "guard_trip":
                    hal.set_p(STALL_TRIP_PIN, "1")
                break
            time.sleep(0.002)
        time.sleep(0.6)
        rows = self.drain()
        hal.set_p("drv5-fb.in1", "0.0")
        hal.set_p(STALL_TRIP_PIN, "0")
        lc.errors.poll()
        cmd_all = rows[:, 0] * 1e-3  # leg_1: the fastest
        if case in dry_at:  # from the last period on the stream's path (the FIFO ran dry after it)
            # the path the stream commands (the follower lead makes motion's offsets command the sample itself): the
            # guard's stop leaves it (0.5 um: the follower's ripple is 0.09 um)
            path = base[0] + x[:, 0]
            first_on = int(np.flatnonzero(np.abs(cmd_all - cmd_all[0]) > 0)[0]) if np.any(cmd_all != cmd_all[0]) else 0
            off = np.array([np.min(np.abs(path - c)) for c in cmd_all[first_on:]])
            left = first_on + int(np.flatnonzero(off > 5e-7)[0]) if np.any(off > 5e-7) else len(cmd_all) - 1
            t_cmd = float(rows[max(left - 1, 0), 6])
        sel = rows[:, 6] >= t_cmd
        r = rows[sel]
        cmd = r[:, 0] * 1e-3  # leg_1: the fastest
        step = np.abs(np.diff(cmd))
        if case == "guard_trip" or case in dry_at:
            react = np.flatnonzero(step / DT < 0.99 * SPEED) if case in ("guard_trip", "stream_dry") else np.zeros(1)
            rest = np.flatnonzero(step < 1e-12)
            first, stop = int(react[0]), int(rest[0]) if rest.size else len(step)
        else:
            held = np.flatnonzero(step < 1e-12)
            first = stop = int(held[0]) if held.size else len(step)
        out = {"latency_s": first * DT, "travel_m": float(abs(cmd[stop] - cmd[0]))}
        if case == "guard_trip" or case in dry_at:
            # over the whole run (the stream's own ramps included) and where its largest value falls from the
            # first period off the stream's path
            acc_all = np.abs(np.diff(np.diff(cmd_all))) / DT**2
            k_max = int(np.argmax(acc_all))
            k0 = int(np.flatnonzero(rows[:, 6] >= t_cmd)[0])
            out["largest_acceleration_m_s2"] = float(acc_all.max())
            out["largest_at_period"] = float(k_max + 1 - k0)
            out["largest_in_stop_m_s2"] = float(acc_all[k0:].max()) if k0 < acc_all.size else 0.0
        lc.command.state(lc.lcnc.STATE_ESTOP)
        lc.command.wait_complete()
        time.sleep(0.2)
        self.drain()
        return out


def main() -> int:
    why = available()
    if why:
        print(json.dumps({"skipped": f"LinuxCNC: {why}"}))
        return 0
    out: dict[str, Any] = {"speed_mm_s": SPEED * 1e3, "repeats": REPEATS}
    with tempfile.TemporaryDirectory() as tmp:
        ini = linuxcnc_driver_config(load_geometry(config_dir() / "moog_5000e.yaml")).write(Path(tmp) / "driver")
        with LinuxCnc(ini, Path(tmp) / "log") as lc:
            rig = Rig(lc)
            cases = ("estop_nml", "machine_off_nml", "following_error", "guard_trip", "stream_dry",
                     "stream_dry_accelerating", "stream_dry_decelerating")
            only = [c for c in os.environ.get("HEXAPOD_BENCH_CASES", "").split(",") if c]
            for case in [c for c in cases if not only or c in only]:
                runs = [rig.run(case) for _ in range(REPEATS)]
                lat = np.array([r["latency_s"] for r in runs]) * 1e3
                trav = np.array([r["travel_m"] for r in runs]) * 1e3
                res = {"travel_mm_median": round(float(np.median(trav)), 3), "travel_mm_max": round(float(trav.max()), 3)}
                if not case.startswith("stream_dry"):  # a dry stream has no command to time: the guard times its stop
                    res = {"latency_ms_median": round(float(np.median(lat)), 1),
                           "latency_ms_max": round(float(lat.max()), 1), **res}
                if "largest_acceleration_m_s2" in runs[0]:
                    worst = max(runs, key=lambda r: r["largest_acceleration_m_s2"])
                    res["largest_acceleration_m_s2"] = round(worst["largest_acceleration_m_s2"], 3)
                    res["largest_at_period"] = int(worst["largest_at_period"])
                    res["largest_in_stop_m_s2"] = round(max(r["largest_in_stop_m_s2"] for r in runs), 3)
                out[case] = res
                say(f"{case}: {res}")
            del rig
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
