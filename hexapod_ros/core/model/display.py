"""What the cell's 3-D display shows, as plain numbers (the node turns them into markers).

Legs are coloured by the share of stroke used: green in the middle of the stroke, yellow towards
an end, red at an end (|2 f - 1| with f the stroke fraction).
"""

from __future__ import annotations

import numpy as np

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray


def stroke_fraction(geometry: HexapodGeometry, lengths: FloatArray) -> FloatArray:
    """Fraction of stroke (6,) used by each leg: 0 fully retracted, 1 fully extended (not clipped)."""
    return np.asarray((lengths - geometry.stroke_min) / (geometry.stroke_max - geometry.stroke_min))


def stroke_colours(fraction: FloatArray) -> FloatArray:
    """RGBA (6, 4) per leg: green (mid-stroke) -> yellow -> red (at or beyond an end)."""
    d = np.clip(np.abs(2.0 * np.asarray(fraction) - 1.0), 0.0, 1.0)
    red = np.clip(2.0 * d, 0.0, 1.0)
    green = np.clip(2.0 * (1.0 - d), 0.0, 1.0)
    return np.stack([red, green, np.zeros_like(d), np.ones_like(d)], axis=1)


def platform_joints_in_base(geometry: HexapodGeometry, position: FloatArray, rotation: FloatArray) -> FloatArray:
    """B_i (6, 3) in the base frame at a pose."""
    return np.asarray(position + geometry.platform_joints @ np.asarray(rotation).T)
