"""Where the tracker targets of a calibration campaign are, from the cell's true joint centres.

Targets (names as the ingester and the calibration steps use them):
  nest_<k>                fixed in the base frame (three nests on the base define it)
  leg_<i>_ball            tooling ball on leg i's lower body, on the leg axis at `lower_offset` from
                          the base joint A_i: it turns about A_i, so its positions lie on a sphere
                          centred at A_i (paper §3.1)
  rod_<i>_ball            on leg i's upper rod at `upper_offset` from the platform joint B_i: in the
                          platform frame its positions lie on a sphere centred at B_i (paper §3.2)
  platform_reflector_<j>  fixed on the platform (define the platform frame, measure its pose)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.types import FloatArray

LEG_BALLS = [f"leg_{i}_ball" for i in range(1, 7)]
ROD_BALLS = [f"rod_{i}_ball" for i in range(1, 7)]
REFLECTORS = [f"platform_reflector_{j}" for j in range(1, 4)]


@dataclass(frozen=True)
class TargetLayout:
    nests: FloatArray  # (K, 3) base frame, m
    reflectors: FloatArray  # (J, 3) platform frame, m
    lower_offset: float = 0.30  # m from A_i along the leg
    upper_offset: float = 0.12  # m from B_i along the leg, towards A_i

    def names(self) -> list[str]:
        return ([f"nest_{k + 1}" for k in range(len(self.nests))] + [f"leg_{i}_ball" for i in range(1, 7)]
                + [f"rod_{i}_ball" for i in range(1, 7)] + [f"platform_reflector_{j + 1}" for j in range(len(self.reflectors))])


DEFAULT_LAYOUT = TargetLayout(
    nests=np.array([[1.25, 0.0, 0.02], [-0.625, 1.0825, 0.02], [-0.625, -1.0825, 0.02]]),
    reflectors=np.array([[0.55, 0.0, 0.05], [-0.275, 0.476, 0.05], [-0.275, -0.476, 0.05]]),
)


def target_positions(names: list[str], layout: TargetLayout, base_joints: FloatArray, platform_joints_b: FloatArray,
                     platform_position: FloatArray, platform_rotation: FloatArray) -> tuple[FloatArray, list[str]]:
    """True positions (N, 3) in the base frame of named targets, and the unknown names (NaN rows).
    base_joints, platform_joints_b: true A_i, B_i (6, 3) in the base frame at the current pose."""
    out = np.full((len(names), 3), np.nan)
    unknown = []
    u = platform_joints_b - base_joints
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    for k, name in enumerate(names):
        pos = _one(name, layout, base_joints, platform_joints_b, u, platform_position, platform_rotation)
        if pos is None:
            unknown.append(name)
        else:
            out[k] = pos
    return out, unknown


def _index(text: str, size: int) -> int | None:
    return int(text) - 1 if text.isdigit() and 1 <= int(text) <= size else None


def _one(name: str, layout: TargetLayout, a: FloatArray, b: FloatArray, u: FloatArray, p: FloatArray,
         r: FloatArray) -> FloatArray | None:
    parts = name.split("_")
    if len(parts) == 2 and parts[0] == "nest":
        k = _index(parts[1], len(layout.nests))
        return None if k is None else np.asarray(layout.nests[k])
    if len(parts) == 3 and parts[2] == "ball" and parts[0] in ("leg", "rod"):
        i = _index(parts[1], 6)
        if i is None:
            return None
        return np.asarray(a[i] + layout.lower_offset * u[i] if parts[0] == "leg" else b[i] - layout.upper_offset * u[i])
    if len(parts) == 3 and parts[0] == "platform" and parts[1] == "reflector":
        j = _index(parts[2], len(layout.reflectors))
        return None if j is None else np.asarray(p + r @ layout.reflectors[j])
    return None
