"""The fields of the console's commands, checked without ROS: each refusal a RequestError naming the field and the
value (the page shows it; HTTP 400)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.types import FloatArray

#: the largest jog step: 50 mm, or 10 degrees about an axis
STEP_LIMIT_LINEAR, STEP_LIMIT_ANGULAR = 0.05, math.radians(10.0)
PASTE_MAX_CHARS = 4 * 2**20  # an export pasted or dropped on the page: 40 000 points of about 100 characters


def finite(value: Any, field: str) -> float:
    """A finite number (not a bool), else RequestError naming `field`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise RequestError(f"{field} must be a finite number, got {value!r}")
    return float(value)


def jog_frame_axis(body: Mapping[str, Any]) -> tuple[str, str]:
    """(frame, axis) strings of a jog command (their values are checked when the axis is resolved)."""
    frame, axis = body.get("frame", "base"), body.get("axis")
    if not isinstance(frame, str) or not isinstance(axis, str):
        raise RequestError(f"frame and axis must be strings, got {frame!r}, {axis!r}")
    return frame, axis


def jog_step_distance(body: Mapping[str, Any], axis: str) -> float:
    """The signed distance of a jog step (m, or rad about an axis): non-zero, at most the step limit."""
    distance = finite(body.get("distance"), "distance")
    lim = STEP_LIMIT_ANGULAR if axis.startswith("r") else STEP_LIMIT_LINEAR
    if not 0 < abs(distance) <= lim:
        raise RequestError(f"distance must be non-zero and at most {lim:g} (m or rad) per step, got {distance}")
    return distance


def jog_direction(body: Mapping[str, Any]) -> int:
    direction = body.get("direction")
    if direction not in (1, -1) or isinstance(direction, bool):
        raise RequestError(f"direction must be 1 or -1, got {direction!r}")
    return int(direction)


def goto_pose(body: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
    """(position (3,) m, rotation (3, 3)) of a go-to: position_m and tt_rad (tilt-and-torsion: phi, theta, sigma)."""
    p = body.get("position_m")
    tt = body.get("tt_rad", [0.0, 0.0, 0.0])
    if not isinstance(p, list) or len(p) != 3 or not isinstance(tt, list) or len(tt) != 3:
        raise RequestError(f"position_m and tt_rad must be 3 numbers each, got {p!r}, {tt!r}")
    pos = np.array([finite(v, "position_m") for v in p])
    ang = [finite(v, "tt_rad") for v in tt]
    return pos, tt_to_matrix(*ang).reshape(3, 3)


def calibration_step(body: Mapping[str, Any], steps: Sequence[str]) -> str:
    step = body.get("step")
    if step not in steps:
        raise RequestError(f"step must be one of {', '.join(steps)}, got {step!r}")
    return str(step)


def tracker_action_fields(body: Mapping[str, Any], action: str) -> tuple[str, str, str]:
    """(target, text, unit) of an operator-source action (skip, again, abort, paste)."""
    target, text, unit = body.get("target", ""), body.get("text", ""), body.get("unit", "")
    for field, v in (("target", target), ("text", text), ("unit", unit)):
        if not isinstance(v, str):
            raise RequestError(f"{field} must be a string, got {type(v).__name__}")
    if len(text) > PASTE_MAX_CHARS:
        raise RequestError(f"text: {len(text)} characters, at most {PASTE_MAX_CHARS} (import a larger export with "
                           "`hexapod tracker-import FILE`)")
    if action == "paste" and not text.strip():
        raise RequestError("text: empty (paste the export's points, or drop its file)")
    return target, text, unit


def csv_seconds(seconds: float) -> float:
    if not (math.isfinite(seconds) and 0 < seconds <= 7200):
        raise RequestError(f"seconds must be in (0, 7200], got {seconds}")
    return seconds
