"""Time stamps: seconds (float) to ROS's (sec, nanosec) and back, the one pair every module uses."""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000


def split_seconds(t: float) -> tuple[int, int]:
    """(sec, nanosec) of `t` s: sec = floor(t), nanosec truncated and clamped to [0, 999 999 999] (a float just below
    a whole second would round to 10^9, which no stamp holds)."""
    sec = math.floor(t)
    return sec, min(max(int((t - sec) * 1e9), 0), NS_PER_S - 1)


def join_seconds(sec: int, nanosec: int) -> float:
    """Seconds of a (sec, nanosec) stamp."""
    return float(sec) + float(nanosec) * 1e-9
