"""The one seconds <-> (sec, nanosec) pair: truncation, the clamp below a whole second, the round trip."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from hexapod_ros.core.stamps import join_seconds, split_seconds


@given(st.floats(0.0, 4e9, allow_nan=False))
def test_a_split_stamp_is_a_valid_stamp_within_a_nanosecond(t: float) -> None:
    sec, ns = split_seconds(t)
    assert sec == math.floor(t) and 0 <= ns <= 999_999_999
    # a float of 4e9 s has a resolution of about 0.5 us: the stamp is within that and 1 ns of truncation
    assert abs(join_seconds(sec, ns) - t) <= 1e-9 + 2 * math.ulp(t)


def test_just_below_a_whole_second_stays_in_its_second() -> None:
    t = 1798175588.0 - 1e-12  # rounds to ...587.9999999999 at double precision
    sec, ns = split_seconds(t)
    assert ns <= 999_999_999 and sec == math.floor(t)
    assert split_seconds(5.999999999999) == (5, 999_999_999)
    assert split_seconds(-0.25) == (-1, 750_000_000)  # before the epoch: the floor, as ROS's Time holds it
    assert split_seconds(12.5) == (12, 500_000_000) and join_seconds(12, 500_000_000) == 12.5
