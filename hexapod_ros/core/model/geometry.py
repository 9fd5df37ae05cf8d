"""6-6 Gough-Stewart geometry: joint centres, stroke limits, loading and validation.

Conventions (paper §2.2; docs/files.md, "Geometry files"): base frame origin at the barycentre of the base joint
centres A_i, z up; platform frame origin P at the barycentre of the platform joint centres B_i.
Leg i joins A_i (base frame) to B_i (platform frame); its length is |p + R b_i - a_i|.
Everything here is SI (metres). Geometry files state their length unit (`units: {length: mm}`).

Loading refuses, with a message naming the problem, a geometry that cannot be assembled at its
level, centred pose (see level_height_window), duplicate joints, joints far off their best-fit
plane, non-finite values, wrong shapes
and min stroke >= max stroke.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.types import FloatArray

LEG_NAMES: tuple[str, ...] = tuple(f"leg_{i}" for i in range(1, 7))

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}

#: Two joints closer than this (m) are taken as a duplicate.
MIN_JOINT_SEPARATION = 1e-3
#: Largest distance (m) of a joint centre from the best-fit plane of its six joints. Real machines
#: are a few mm out of plane (paper Tables 2-3, up to 1.8 mm); more than this is a wrong file.
MAX_OUT_OF_PLANE = 0.05



@dataclass(frozen=True)
class HexapodGeometry:
    """Joint centres and stroke limits of a 6-6 hexapod, SI units.

    Attributes:
        name: human-readable name.
        base_joints: A_i in the base frame, shape (6, 3), m.
        platform_joints: B_i in the platform frame, shape (6, 3), m.
        stroke_min: shortest joint-to-joint leg length per leg, shape (6,), m.
        stroke_max: longest joint-to-joint leg length per leg, shape (6,), m.
        source: file it came from, if any.
    """

    name: str
    base_joints: FloatArray
    platform_joints: FloatArray
    stroke_min: FloatArray
    stroke_max: FloatArray
    source: str = ""
    level_assembly: FloatArray = field(default_factory=lambda: np.zeros(3), compare=False)

    @property
    def stroke_mid(self) -> FloatArray:
        """Mid-stroke leg lengths (6,), m."""
        return 0.5 * (self.stroke_min + self.stroke_max)

    @property
    def stroke_range(self) -> FloatArray:
        """Stroke (max - min) per leg (6,), m."""
        return self.stroke_max - self.stroke_min

    @property
    def platform_radius(self) -> float:
        """Mean |b_i| (m): the length scale used to make the Jacobian's angular columns dimensionless."""
        return float(np.mean(np.linalg.norm(self.platform_joints, axis=1)))

    def stroke_fraction_lengths(self, fraction: float) -> FloatArray:
        """Leg lengths (6,) at a fraction of the stroke (0 = min, 1 = max), m."""
        return self.stroke_min + fraction * self.stroke_range

    def to_dict(self, unit: str = "mm") -> dict[str, Any]:
        """Plain-data form in `unit`, as written to geometry YAML files."""
        s = 1.0 / LENGTH_UNITS[unit]
        same = bool(np.all(self.stroke_min == self.stroke_min[0]) and np.all(self.stroke_max == self.stroke_max[0]))
        return {
            "name": self.name,
            "units": {"length": unit},
            "base_joints": {n: [float(v) for v in self.base_joints[i] * s] for i, n in enumerate(LEG_NAMES)},
            "platform_joints": {n: [float(v) for v in self.platform_joints[i] * s] for i, n in enumerate(LEG_NAMES)},
            "leg_length": (
                {"min": float(self.stroke_min[0] * s), "max": float(self.stroke_max[0] * s)}
                if same
                else {"min": [float(v) for v in self.stroke_min * s], "max": [float(v) for v in self.stroke_max * s]}
            ),
        }


def _as_joint_array(value: Any, what: str, scale: float) -> FloatArray:
    """Parse six joints given as a mapping leg_1..leg_6 -> [x, y, z] or a list of six triples."""
    if isinstance(value, dict):
        missing = [n for n in LEG_NAMES if n not in value]
        extra = [k for k in value if k not in LEG_NAMES]
        if missing or extra:
            raise GeometryError(
                f"{what}: expected keys {list(LEG_NAMES)}; missing {missing or 'none'}, unknown {extra or 'none'}"
            )
        rows = [value[n] for n in LEG_NAMES]
    elif isinstance(value, (list, tuple, np.ndarray)):
        rows = list(value)
    else:
        raise GeometryError(f"{what}: expected a mapping leg_1..leg_6 -> [x, y, z], got {type(value).__name__}")
    try:
        arr = np.array(rows, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{what}: not a 6 x 3 table of numbers ({exc})") from None
    if arr.shape != (6, 3):
        raise GeometryError(f"{what}: expected 6 joints of 3 coordinates (6 x 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = [f"{LEG_NAMES[i]}={arr[i].tolist()}" for i in range(6) if not np.all(np.isfinite(arr[i]))]
        raise GeometryError(f"{what}: non-finite coordinates: {', '.join(bad)}")
    return arr * scale


def _as_stroke(value: Any, what: str, scale: float) -> FloatArray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (6,)).copy()
    except (TypeError, ValueError):
        raise GeometryError(f"{what}: expected one number or six numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what}: non-finite value in {arr.tolist()}")
    if np.any(arr <= 0):
        raise GeometryError(f"{what}: leg lengths must be positive, got {arr.tolist()}")
    return arr * scale


def _check_joint_set(pts: FloatArray, what: str, frame: str) -> None:
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    iu = np.triu_indices(6, 1)
    close = [(i, j) for i, j in zip(*iu, strict=False) if d[i, j] < MIN_JOINT_SEPARATION]
    if close:
        pairs = ", ".join(f"{LEG_NAMES[i]}/{LEG_NAMES[j]} ({d[i, j] * 1e3:.3f} mm apart)" for i, j in close)
        raise GeometryError(f"{what}: duplicate joint centres: {pairs}")
    centred = pts - pts.mean(axis=0)
    _, s, vt = np.linalg.svd(centred)
    if s[1] < 1e-6:
        raise GeometryError(f"{what}: the six joint centres are collinear; they must span a plane")
    off = np.abs(centred @ vt[2])
    worst = int(np.argmax(off))
    if off[worst] > MAX_OUT_OF_PLANE:
        raise GeometryError(
            f"{what}: {LEG_NAMES[worst]} is {off[worst] * 1e3:.1f} mm off the best-fit plane of the {frame} joints "
            f"(limit {MAX_OUT_OF_PLANE * 1e3:.0f} mm); joint centres of a 6-6 hexapod lie (nearly) in one plane"
        )


def level_height_window(
    base: FloatArray, platform: FloatArray, rmin: FloatArray, rmax: FloatArray
) -> tuple[FloatArray, float, float, FloatArray]:
    """Heights at which a level platform, centred above the base, has every leg inside its stroke.

    Level and centred: R = I and P on the base z axis (p = (0, 0, z)), the neutral pose every hexapod
    is built around; with the paper's frame conventions the origins are the barycentres of the A_i
    and of the B_i, so this is the platform centred above the base. Leg i has vector p - d_i with
    d_i = A_i - B_i and horizontal span
    h_i = |p_xy - d_i,xy|; its feasible heights are z in [d_iz + sqrt(max(rmin^2 - h_i^2, 0)),
    d_iz + sqrt(rmax^2 - h_i^2)] (platform above the base), empty when h_i > rmax.

    Returns (p_xy (2,), z_low, z_high, h (6,)): the window is empty when z_low > z_high.
    """
    d = base - platform
    p_xy = np.zeros(2)
    h = np.hypot(p_xy[0] - d[:, 0], p_xy[1] - d[:, 1])
    if np.any(h > rmax):
        return p_xy, float("inf"), float("-inf"), h
    upper = d[:, 2] + np.sqrt(rmax**2 - h**2)
    lower = d[:, 2] + np.sqrt(np.maximum(rmin**2 - h**2, 0.0))
    return p_xy, float(np.max(lower)), float(np.min(upper)), h


def make_geometry(
    name: str,
    base_joints: FloatArray,
    platform_joints: FloatArray,
    stroke_min: FloatArray | float,
    stroke_max: FloatArray | float,
    source: str = "",
) -> HexapodGeometry:
    """Validate arrays (SI) and build a HexapodGeometry; raises GeometryError naming the problem."""
    a = _as_joint_array(base_joints, "base_joints", 1.0)
    b = _as_joint_array(platform_joints, "platform_joints", 1.0)
    rmin = _as_stroke(stroke_min, "leg_length.min", 1.0)
    rmax = _as_stroke(stroke_max, "leg_length.max", 1.0)
    bad = [f"{LEG_NAMES[i]}: min {rmin[i] * 1e3:.3f} mm >= max {rmax[i] * 1e3:.3f} mm" for i in range(6) if rmin[i] >= rmax[i]]
    if bad:
        raise GeometryError("leg_length: min stroke must be below max stroke (" + "; ".join(bad) + ")")
    _check_joint_set(a, "base_joints", "base")
    _check_joint_set(b, "platform_joints", "platform")
    p_xy, z_low, z_high, span = level_height_window(a, b, rmin, rmax)
    if not z_low <= z_high:
        over = span - rmax
        worst = int(np.argmax(over))
        if over[worst] > 0:
            why = (f"{LEG_NAMES[worst]} spans {span[worst] * 1e3:.1f} mm horizontally, longer than its longest "
                   f"length {rmax[worst] * 1e3:.1f} mm")
        else:
            why = (f"the legs' height windows do not overlap (lowest top {z_high * 1e3:.1f} mm < "
                   f"highest bottom {z_low * 1e3:.1f} mm)")
        hint = ""
        for pts, frame in ((a, "base"), (b, "platform")):
            c = pts.mean(axis=0)
            if np.linalg.norm(c[:2]) > 0.01:
                hint += (f" The {frame} joints' barycentre is at ({c[0] * 1e3:.1f}, {c[1] * 1e3:.1f}) mm, not at the "
                         f"{frame} frame origin as the frame convention puts it.")
        raise GeometryError(
            f"geometry '{name}' cannot be assembled: at the level pose centred above the base (P on the base "
            f"z axis), {why}.{hint} Check the joint coordinates and their signs."
        )
    p = np.array([p_xy[0], p_xy[1], 0.5 * (z_low + z_high)])
    return HexapodGeometry(name=name, base_joints=a, platform_joints=b, stroke_min=rmin, stroke_max=rmax,
                           source=source, level_assembly=p)


def geometry_from_dict(data: Any, source: str = "") -> HexapodGeometry:
    """Build a geometry from the YAML structure (see config/moog_5000e.yaml)."""
    if not isinstance(data, dict):
        raise GeometryError(f"{source or 'geometry'}: expected a mapping at top level, got {type(data).__name__}")
    for key in ("base_joints", "platform_joints", "leg_length"):
        if key not in data:
            raise GeometryError(f"{source or 'geometry'}: missing required key '{key}'")
    units = data.get("units")
    if not isinstance(units, dict) or "length" not in units:
        raise GeometryError(f"{source or 'geometry'}: 'units: {{length: mm|m|cm|in}}' is required so lengths are unambiguous")
    unit = str(units["length"])
    if unit not in LENGTH_UNITS:
        raise GeometryError(f"units.length: unknown unit '{unit}' (known: {', '.join(LENGTH_UNITS)})")
    scale = LENGTH_UNITS[unit]
    ll = data["leg_length"]
    if not isinstance(ll, dict) or "min" not in ll or "max" not in ll:
        raise GeometryError("leg_length: expected a mapping with 'min' and 'max'")
    return make_geometry(
        name=str(data.get("name", Path(source).stem if source else "unnamed")),
        base_joints=_as_joint_array(data["base_joints"], "base_joints", scale),
        platform_joints=_as_joint_array(data["platform_joints"], "platform_joints", scale),
        stroke_min=_as_stroke(ll["min"], "leg_length.min", scale),
        stroke_max=_as_stroke(ll["max"], "leg_length.max", scale),
        source=source,
    )


def load_geometry(path: str | Path) -> HexapodGeometry:
    """Load and validate a geometry YAML file; GeometryError names the file and the problem."""
    from hexapod_ros.core.config_file import parse_guarded, read_yaml_file  # it imports GeometryError from here

    p = Path(path)
    data = read_yaml_file(p, "geometry file")
    try:
        return parse_guarded(lambda d: geometry_from_dict(d, source=str(p.resolve())), data, "geometry")
    except GeometryError as exc:
        raise GeometryError(f"geometry file '{p}': {exc}") from None


def save_geometry(geom: HexapodGeometry, path: str | Path, unit: str = "mm", header: str = "") -> None:
    """Write a geometry YAML file (lengths in `unit`, stated in the file)."""
    lines = [f"# {ln}" for ln in header.splitlines()] if header else []
    lines.append(f"# UNITS: lengths in {unit}.")
    Path(path).write_text("\n".join(lines) + "\n" + yaml.safe_dump(geom.to_dict(unit), sort_keys=False), encoding="utf-8")
