"""What the console's page draws and reads out, from the measured legs: one JSON-ready snapshot.

The legs (controller units, as the encoders report) are converted to real lengths by the model's
actuator corrections, the platform pose comes from forward kinematics seeded with the last pose, and
each leg gets its stroke used (0 at the shortest, 1 at the longest) and its margin to the nearer end.
SI inside; the page labels mm and degrees.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_tt
from hexapod_ros.core.types import FloatArray


@dataclass
class PlatformView:
    """Forward kinematics of the measured legs, seeded with the previous solution."""

    kin: Kinematics
    to_real: Callable[[FloatArray], FloatArray]
    _seed_p: FloatArray | None = None
    _seed_r: FloatArray | None = None
    _last: dict[str, object] = field(default_factory=dict)

    def pose(self, legs: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """(position (3,), rotation (3, 3)) of the platform for actuator lengths (6,), or None when the
        legs have no solution (outside the stroke, another assembly mode)."""
        legs = np.asarray(legs, dtype=np.float64)
        key = legs.tobytes()
        if key == self._last.get("legs") and self._seed_p is not None and self._seed_r is not None:
            return self._seed_p, self._seed_r  # the platform at rest: the same legs, the same pose
        real = self.to_real(legs)
        fk = self.kin.forward(real, self._seed_p, self._seed_r)
        self._last["legs"] = key
        if not bool(fk.success[0]):
            self._seed_p = self._seed_r = None
            self._last.pop("legs", None)
            return None
        self._seed_p, self._seed_r = fk.position[0], fk.rotation[0]
        return fk.position[0], fk.rotation[0]

    def snapshot(self, legs: FloatArray) -> dict[str, object]:
        """The view of actuator lengths (6,) m: joints for the 3-D view, pose, legs and their strokes."""
        g = self.kin.geometry
        real = self.to_real(np.asarray(legs, dtype=np.float64))
        span = g.stroke_max - g.stroke_min
        out: dict[str, object] = {
            "legs_m": [float(v) for v in legs],
            "stroke_used": [float(v) for v in (real - g.stroke_min) / span],
            "stroke_margin_m": [float(v) for v in np.minimum(real - g.stroke_min, g.stroke_max - real)],
            "base_joints_m": g.base_joints.tolist(),
        }
        pose = self.pose(legs)
        if pose is None:
            out.update(pose=None, platform_joints_m=None)
            return out
        p, r = pose
        phi, theta, sigma = (float(np.asarray(a).reshape(-1)[0]) for a in matrix_to_tt(r[None]))
        out["pose"] = {"position_m": p.tolist(), "tt_rad": [phi, theta, sigma], "rotation": r.tolist()}
        out["platform_joints_m"] = (p + g.platform_joints @ r.T).tolist()
        return out
