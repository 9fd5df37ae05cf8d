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
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.config_file import read_yaml_file
from hexapod_ros.core.errors import ConfigurationError, HexapodError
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

    def __post_init__(self) -> None:
        nests, refl = np.asarray(self.nests, dtype=np.float64), np.asarray(self.reflectors, dtype=np.float64)
        if nests.ndim != 2 or nests.shape[1] != 3 or nests.shape[0] < 3 or not np.all(np.isfinite(nests)):
            raise ConfigurationError(f"target layout: nests must be at least 3 finite [x, y, z] (m), got {nests.tolist()}")
        if refl.ndim != 2 or refl.shape[1] != 3 or refl.shape[0] < 3 or not np.all(np.isfinite(refl)):
            raise ConfigurationError(f"target layout: reflectors must be at least 3 finite [x, y, z] (m), got "
                                     f"{refl.tolist()}")
        if np.linalg.svd(nests - nests.mean(axis=0), compute_uv=False)[1] < 0.05:
            raise ConfigurationError("target layout: the nests are nearly collinear (they must span the base frame)")
        if np.linalg.svd(refl - refl.mean(axis=0), compute_uv=False)[1] < 0.01:
            raise ConfigurationError("target layout: the reflectors are nearly collinear (they must give the platform's "
                                     "orientation)")
        for name in ("lower_offset", "upper_offset"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= 5.0):
                raise ConfigurationError(f"target layout: {_FILE_KEYS[name]} must be in [0, 5] m, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        """The layout as its file holds it (m): what the calibration node records in the bag."""
        return {"nests": np.asarray(self.nests).tolist(), "reflectors": np.asarray(self.reflectors).tolist(),
                "leg_ball_offset": float(self.lower_offset), "rod_ball_offset": float(self.upper_offset)}

    @staticmethod
    def from_dict(data: Any, source: str = "target layout") -> TargetLayout:
        if not isinstance(data, dict):
            raise ConfigurationError(f"{source}: a mapping of nests, reflectors, leg_ball_offset, rod_ball_offset")
        unknown = sorted(set(data) - {"nests", "reflectors", "leg_ball_offset", "rod_ball_offset"})
        if unknown:
            raise ConfigurationError(f"{source}: unknown keys {unknown} (known: nests, reflectors, leg_ball_offset, "
                                     "rod_ball_offset)")
        try:
            nests = np.array(data.get("nests", DEFAULT_LAYOUT.nests), dtype=np.float64)
            refl = np.array(data.get("reflectors", DEFAULT_LAYOUT.reflectors), dtype=np.float64)
            lower = float(data.get("leg_ball_offset", DEFAULT_LAYOUT.lower_offset))
            upper = float(data.get("rod_ball_offset", DEFAULT_LAYOUT.upper_offset))
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"{source}: {exc} (nests and reflectors are lists of [x, y, z] in m)") from None
        try:
            return TargetLayout(nests, refl, lower, upper)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{source}: {exc}") from None

    def names(self) -> list[str]:
        return ([f"nest_{k + 1}" for k in range(len(self.nests))] + [f"leg_{i}_ball" for i in range(1, 7)]
                + [f"rod_{i}_ball" for i in range(1, 7)] + [f"platform_reflector_{j + 1}" for j in range(len(self.reflectors))])


DEFAULT_LAYOUT = TargetLayout(
    nests=np.array([[1.25, 0.0, 0.02], [-0.625, 1.0825, 0.02], [-0.625, -1.0825, 0.02]]),
    reflectors=np.array([[0.55, 0.0, 0.05], [-0.275, 0.476, 0.05], [-0.275, -0.476, 0.05]]),
)


_FILE_KEYS = {"lower_offset": "leg_ball_offset", "upper_offset": "rod_ball_offset"}


def load_layout(path: str | Path | None) -> TargetLayout:
    """The cell's target layout from its file (config/targets.yaml's format), or the default (path None or '')."""
    if not path:
        return DEFAULT_LAYOUT
    try:
        data = read_yaml_file(Path(path), "target layout")
    except HexapodError as exc:
        raise ConfigurationError(str(exc)) from None
    return TargetLayout.from_dict(data, f"target layout '{path}'")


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
