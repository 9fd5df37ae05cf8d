"""What one motion at a time and the guard's seal cost per command (issue 25), next to what the guard
already spent on a setpoint in the same run: the check of every tier (core.motion.guard, one pose).

  setpoint: Guard.check of one pose (the baseline), MotionArbiter.offer_setpoint, Sealer.seal and
            Verifier.check of one LegSetpoint's content
  segment:  the same seal and verification of a 50-sample leg trajectory segment (0.5 s at 100 Hz)

Prints JSON: microseconds per call (median of 5 repeats)."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.model.geometry import LEG_NAMES, load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.motion.arbiter import MotionArbiter
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.motion.seal import (
    CHANNEL_SEGMENT,
    CHANNEL_SETPOINT,
    Sealer,
    Verifier,
    create_key,
    load_key,
    segment_content,
    setpoint_content,
)
from hexapod_ros.resources import config_dir


def per_call_us(fn: Any, n: int) -> float:
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(runs))


def main() -> None:
    kin = Kinematics(load_geometry(config_dir() / "moog_5000e.yaml"))
    guard = Guard(kin)
    p, r = kin.home_position[None], kin.home_rotation[None]
    guard.check(p, r)  # compiled kernels warm
    key = load_key(create_key(Path(tempfile.mkdtemp()) / "cell.key"))
    sealer, verifier = Sealer(key), Verifier(key)
    arb = MotionArbiter()
    x0 = kin.leg_lengths(p, r)[0]

    def arbiter(k: int) -> None:
        t = 1000.0 + 0.02 * k
        arb.offer_setpoint(t, t + 0.1, x0 + 1e-5 * k)

    content = setpoint_content(12, 34, x0.tolist())

    def seal_and_verify(k: int) -> None:
        c, mac = sealer.seal(CHANNEL_SETPOINT, content)
        verifier.check(CHANNEL_SETPOINT, c, mac, content)

    tf = np.arange(50) * 0.01
    xs, vs = np.tile(x0, (50, 1)), np.zeros((50, 6))

    def segment(k: int) -> None:
        body = segment_content(7, k, 0, False, 12, 34, LEG_NAMES, tf, xs, vs)
        c, mac = sealer.seal(CHANNEL_SEGMENT, body)
        verifier.check(CHANNEL_SEGMENT, c, mac, body)

    out = {
        "setpoint_guard_check_us": per_call_us(lambda k: guard.check(p, r), 2000),
        "setpoint_arbiter_us": per_call_us(arbiter, 20000),
        "setpoint_seal_and_verify_us": per_call_us(seal_and_verify, 20000),
        "segment50_seal_and_verify_us": per_call_us(segment, 5000),
    }
    out["setpoint_added_share_of_guard_check"] = (out["setpoint_arbiter_us"] + out["setpoint_seal_and_verify_us"]) \
        / out["setpoint_guard_check_us"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
