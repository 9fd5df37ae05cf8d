"""The ISO 9283 path test on the cell (issue 16): which paths, at which speeds, and the path
characteristics of what the tracker measured on the move.

Paths, in the diagonal plane of the pose test's cube (`pose_test.iso_test_cube`), at the work
orientation:
  linear  P2 -> P4, the plane's diagonal through P1 (§8.2);
  circle  centred on P1 in the plane, radius 0.4 x the cube's side (the standard's large circle: a
          diameter of 80 % of the side), counter-clockwise seen along +u x e_z, two arcs;
  corner  P5 -> P2 -> P3: a right angle at P2 (horizontal, then vertical), stopping there (§8.5).
Speeds: fractions of the rated speed (§8.2: 100 %, 50 %, 10 %). A traversal's label is
"<path> <percent>% cycle <c> at <commanded speed> mm/s" (events path_started, path_waypoint (one per
planner waypoint), path_done around it).

Measurement: the tracker in continuous mode (`tracker_ingester`, source "continuous", 50 Hz on the
simulated cell: one sample per step of its 20 ms servo batches) on one reflector,
whose commanded path is the TCP's shifted by the commanded rotation applied to the reflector's
platform coordinates; or on the three reflectors at once (a six-degree-of-freedom target), whose
fitted platform pose gives the TCP itself. Samples are taken between the traversal's events.

Characteristics per path and speed: AT, RT (`iso9283.path_characteristics`, crossings of the planes
normal to the commanded path at 200 points of it by the attained path, a cubic spline in time through
the samples), for the corner CR and CO, and from the linear
path's steady part (its middle half by arc length) AV, RV, FV with the path speed of each sample
over a window of `SPEED_WINDOW` s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import PATH_TEST, CampaignData
from hexapod_ros.core.errors import CalibrationError, RequestError
from hexapod_ros.core.model.calibrated_model import CalibratedModel
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.performance.iso9283 import (
    PathCharacteristics,
    abc_deviation,
    corner_characteristics,
    crossings,
    path_characteristics,
    path_velocity,
)
from hexapod_ros.core.performance.pose_test import ContinuousSamples, IsoTestCube, iso_test_cube
from hexapod_ros.core.types import FloatArray

STEP = PATH_TEST
PATHS = ("linear", "circle", "corner")
#: the standard's speeds, fractions of the rated speed
SPEEDS = (1.0, 0.5, 0.1)
LABEL = re.compile(r"^(linear|circle|corner) (\d+(?:\.\d+)?)% cycle (\d+) at (\d+(?:\.\d+)?) mm/s$")
#: s, the window over which a sample's path speed is taken (centred differences)
SPEED_WINDOW = 0.1
#: points of the commanded path where the attained paths' crossings are taken
N_COMMANDED = 200


@dataclass(frozen=True)
class PathSpec:
    """One test path: the start the cell moves to first, the planner's waypoints (path_type 1 linear, 2
    circular (via, end) pairs), and the commanded geometry for the analysis."""

    name: str
    start: FloatArray  # (3,) m
    path_type: int
    waypoints: FloatArray  # (W, 3) m
    commanded: FloatArray  # (K, 3) m, dense points of the commanded path, in order
    tangents: FloatArray  # (K, 3) unit
    corner: tuple[FloatArray, FloatArray, FloatArray] | None = None  # incoming start, corner, outgoing end

    @property
    def length(self) -> float:
        """m, along the commanded path (a circle's closing segment back to its start included)."""
        pts = np.vstack([self.commanded, self.commanded[:1]]) if self.name == "circle" else self.commanded
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def _polyline(points: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """Dense points (about n) and unit tangents of the polyline through points (W, 3), each corner once."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(seg <= 0):
        raise RequestError("a test path's waypoints must not repeat a point")
    pts, tans = [points[:1]], [((points[1] - points[0]) / seg[0])[None]]
    for k in range(len(seg)):
        m = max(2, round(n * seg[k] / seg.sum()))
        s = np.linspace(0.0, 1.0, m)[1:, None]
        t = (points[k + 1] - points[k]) / seg[k]
        pts.append(points[k] + s * (points[k + 1] - points[k]))
        tans.append(np.repeat(t[None], m - 1, axis=0))
    return np.vstack(pts), np.vstack(tans)


def _arc(a: FloatArray, via: FloatArray, b: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """n points (the start, not the end) and unit tangents of the circular arc a -> via -> b."""
    u, w = via - a, b - a
    normal = np.cross(u, w)
    if np.linalg.norm(normal) < 1e-9 * np.linalg.norm(u) * np.linalg.norm(w):
        raise RequestError("a circular arc's start, via and end points are in line")
    # the circumcentre of the triangle (a, via, b)
    centre = a + ((u @ u) * np.cross(w, normal) + (w @ w) * np.cross(normal, u)) / (2.0 * (normal @ normal))
    r = float(np.linalg.norm(a - centre))
    e1 = (a - centre) / r
    k = normal / np.linalg.norm(normal)
    e2 = np.cross(k, e1)

    def angle(p: FloatArray) -> float:
        d = p - centre
        return float(np.arctan2(d @ e2, d @ e1) % (2 * np.pi))

    end = angle(b) if angle(b) > 0 else 2 * np.pi
    ang = np.linspace(0.0, end, n, endpoint=False)
    pts = centre + r * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    tan = -np.sin(ang)[:, None] * e1 + np.cos(ang)[:, None] * e2
    return pts, tan


def path_spec(name: str, start: FloatArray, waypoints: FloatArray) -> PathSpec:
    """The test path `name` (`PATHS`) from `start` through the planner's waypoints (W, 3): its dense
    commanded points, tangents and, for the corner, the corner's three points."""
    if name not in PATHS:
        raise RequestError(f"unknown test path '{name}' (known: {', '.join(PATHS)})")
    st = np.asarray(start, dtype=np.float64).reshape(3)
    wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    if name == "circle":
        if len(wp) % 2 or not len(wp):
            raise RequestError(f"a circle's waypoints are (via, end) pairs, got {len(wp)} points")
        arcs, a = [], st
        for k in range(0, len(wp), 2):
            arcs.append(_arc(a, wp[k], wp[k + 1], 2 * N_COMMANDED // (len(wp) // 2)))
            a = wp[k + 1]
        return PathSpec(name, st, 2, wp, np.vstack([p for p, _ in arcs]), np.vstack([t for _, t in arcs]))
    pts, tans = _polyline(np.vstack([st, wp]), N_COMMANDED)
    corner = (st, wp[0].copy(), wp[1].copy()) if name == "corner" and len(wp) >= 2 else None
    return PathSpec(name, st, 1, wp, pts, tans, corner)


def iso_test_paths(cube: IsoTestCube, names: tuple[str, ...] = PATHS) -> list[PathSpec]:
    """The paths of the module's docstring in the cube's diagonal plane."""
    bad = [n for n in names if n not in PATHS]
    if bad or not names:
        raise RequestError(f"unknown test paths {bad} (known: {', '.join(PATHS)})")
    p1, p2, p3, p4, p5 = cube.positions
    u = (p2 - p5) / np.linalg.norm(p2 - p5)  # horizontal direction of the plane
    ez = np.array([0.0, 0.0, 1.0])
    out = []
    for name in names:
        if name == "linear":
            out.append(path_spec(name, p2, p4[None]))
        elif name == "circle":
            r = 0.4 * cube.side
            out.append(path_spec(name, p1 + r * u, np.array([p1 + r * ez, p1 - r * u, p1 - r * ez, p1 + r * u])))
        else:
            out.append(path_spec(name, p5, np.array([p2, p3])))
    return out


def path_test_plan(guard: Guard, names: tuple[str, ...], speeds: tuple[float, ...], cycles: int, rated_speed: float,
                   rotation: FloatArray | None = None) -> tuple[IsoTestCube, list[tuple[PathSpec, float, int, str]]]:
    """(cube, [(path, speed fraction, cycle, label)]) in running order: per path, per speed, the cycles.
    rated_speed: m/s; rotation (3, 3): the test orientation (None: the work orientation; the paths run at
    the cube's `rotation`)."""
    if not (math.isfinite(rated_speed) and 0 < rated_speed <= 1.0):
        raise RequestError(f"the path test's rated speed must be in (0, 1] m/s, got {rated_speed}")
    if not (isinstance(cycles, int) and 1 <= cycles <= 1000):
        raise RequestError(f"path_test_cycles must be an integer in [1, 1000], got {cycles!r}")
    if not speeds or any(not (math.isfinite(s) and 0 < s <= 1) for s in speeds):
        raise RequestError(f"path test speeds must be fractions of the rated speed in (0, 1], got {list(speeds)}")
    cube = iso_test_cube(guard, rotation=rotation)
    plan = []
    for spec in iso_test_paths(cube, names):
        for v in speeds:
            for c in range(1, cycles + 1):
                plan.append((spec, float(v), c, f"{spec.name} {_percent(v)}% cycle {c} at "
                                                f"{rated_speed * v * 1e3:.6g} mm/s"))
    return cube, plan


def _percent(v: float) -> str:
    return f"{v * 100:g}"


# ---------------------------------------------------------------------------------------- analysis
@dataclass
class Traversal:
    path: str
    percent: float
    cycle: int
    speed: float  # m/s, commanded
    commanded_rotation: FloatArray  # (3, 3)
    times: FloatArray  # (M,) s
    positions: FloatArray  # (M, 3) m, of the measured point (TCP or reflector), model base frame
    spec: PathSpec  # the commanded path, from the recorded start and waypoints
    rotations: FloatArray | None = None  # (M, 3, 3) attained, when a 6-DoF target measured them


@dataclass
class PathTestResult:
    """Per (path, speed): the characteristics; what was measured; what could not be computed and why."""

    measured_point: str  # "TCP (6-DoF target)" or the reflector's name
    rows: dict[tuple[str, float], dict[str, Any]] = field(default_factory=dict)
    traversals: list[Traversal] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {"measured_point": self.measured_point,
                "paths": [{"path": p, "speed_percent": v, **{k: val for k, val in row.items() if not k.startswith("_")}}
                          for (p, v), row in sorted(self.rows.items())],
                "warnings": self.warnings}


def _traversals(data: CampaignData, model: CalibratedModel) -> tuple[list[Traversal], str, list[str]]:
    """The continuous samples of each complete traversal (path_started .. path_done of one label), as
    positions of the TCP (all three reflectors in one sample: a 6-DoF target) or of the one reflector."""
    samples = ContinuousSamples(data, model)
    warnings: list[str] = []
    starts: dict[str, Any] = {}
    waypoints: dict[str, list[FloatArray]] = {}
    out: list[Traversal] = []
    measured = ""
    for ev in data.events:
        if ev.step != STEP:
            continue
        if ev.event == "path_started":
            starts[ev.label] = ev
            waypoints[ev.label] = []
        elif ev.event == "path_waypoint" and ev.label in waypoints:
            waypoints[ev.label].append(ev.commanded_position)
        elif ev.event == "path_done" and ev.label in starts:
            m = LABEL.match(ev.label)
            st = starts.pop(ev.label)
            wp = waypoints.pop(ev.label)
            if m is None or not wp:
                warnings.append(f"traversal '{ev.label}' is not a test path with waypoints: left out")
                continue
            t, pos, rot, what = samples.poses(st.stamp, ev.stamp, st.commanded_rotation)
            if len(t) < 5:
                warnings.append(f"{ev.label}: {len(t)} continuous samples (the tracker's continuous mode was off?)")
                continue
            measured = measured or what
            out.append(Traversal(m.group(1), float(m.group(2)), int(m.group(3)), float(m.group(4)) * 1e-3,
                                 st.commanded_rotation, t, pos,
                                 path_spec(m.group(1), st.commanded_position, np.array(wp)), rot))
    for label in starts:
        warnings.append(f"{label}: started but not done (cut short): left out")
    return out, measured, warnings


def path_speeds(times: FloatArray, positions: FloatArray, window: float = SPEED_WINDOW) -> tuple[FloatArray, FloatArray]:
    """(times (M',), path speeds (M',) m/s) by centred differences over `window` s (samples whose window
    lies inside the record)."""
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    lo = np.searchsorted(t, t - window / 2, "left")
    hi = np.searchsorted(t, t + window / 2, "right") - 1
    ok = (t - window / 2 >= t[0]) & (t + window / 2 <= t[-1]) & (hi > lo)
    lo, hi = lo[ok], hi[ok]
    v = np.linalg.norm(x[hi] - x[lo], axis=1) / (t[hi] - t[lo])
    return t[ok], v


def path_test_characteristics(data: CampaignData, model: CalibratedModel) -> PathTestResult:
    """Every characteristic per (path, speed) of the path test in `data`, in the model's frames; the
    commanded paths from the recorded start and waypoints of each traversal, its speed from its label."""
    trav, measured, warnings = _traversals(data, model)
    if not trav:
        raise CalibrationError("no complete traversal of the path test with continuous tracker samples in the bag")
    res = PathTestResult(measured, warnings=warnings, traversals=trav)
    groups: dict[tuple[str, float], list[Traversal]] = {}
    for tr in trav:
        groups.setdefault((tr.path, tr.percent), []).append(tr)
    for (name, pct), trs in groups.items():
        spec = trs[0].spec
        if any(np.abs(t.spec.commanded[[0, -1]] - spec.commanded[[0, -1]]).max() > 1e-9 for t in trs):
            raise CalibrationError(f"{name} {pct:g}% was commanded along two different paths in one test: one bag "
                                   "per test")
        speed = trs[0].speed
        row: dict[str, Any] = {"cycles": len(trs), "commanded_speed_mm_s": speed * 1e3, "path_length_mm": spec.length * 1e3}
        paths = [_densified(t) for t in trs]
        if len(trs) >= 2:
            try:
                if spec.corner is None:
                    ch = path_characteristics(spec.commanded, paths, spec.tangents)
                else:  # AT and RT along the outgoing and incoming legs, not across the corner's direction jump
                    ch = _corner_path_characteristics(spec, paths)
                row.update(at_mm=ch.at_p * 1e3, rt_mm=ch.rt_p * 1e3, _path=ch)
                used = np.asarray(ch.used, dtype=bool) if ch.used is not None else np.ones(len(spec.commanded), bool)
                left = ch.left_out()
                row.update(points_total=int(used.size), points_used=int(used.sum()), points_left_out=left)
                if left:
                    where = ", ".join(f"{v} at the {k}" for k, v in left.items())
                    why = ("the attained paths do not cross those points' normal planes (they end before them or "
                           "start after them)")
                    if spec.corner is not None and left.get("middle"):
                        why += "; the 4 around the corner are left out for its direction jump"
                    res.warnings.append(f"{name} {pct:g}%: AT and RT over {int(used.sum())} of {used.size} "
                                        f"commanded points: {where} left out ({why})")
            except RequestError as exc:
                res.warnings.append(f"{name} {pct:g}%: {exc}")
        else:
            res.warnings.append(f"{name} {pct:g}%: {len(trs)} cycle(s); AT and RT need at least 2")
        if len(trs) >= 2 and all(t.rotations is not None for t in trs):
            row.update(_orientation_along(spec, trs))
        if spec.corner is not None:
            cs = [corner_characteristics(*spec.corner, p) for p in paths]
            row.update(cr_mm=max(c.cr for c in cs) * 1e3, co_mm=max(c.co for c in cs) * 1e3)
        if name == "linear" and len(trs) >= 2:
            steady = [_steady_speeds(spec, t) for t in trs]
            if all(len(s) >= 2 for s in steady):
                pv = path_velocity(speed, steady)
                row.update(av_percent=pv.av * 100, rv_percent=pv.rv * 100, fv_mm_s=pv.fv * 1e3,
                           mean_speeds_mm_s=(pv.mean_speeds * 1e3).tolist())
        res.rows[(name, pct)] = row
    return res


def _orientation_along(spec: PathSpec, trs: list[Traversal]) -> dict[str, Any]:
    """Orientation path accuracy and repeatability (§8.2-8.3 for a, b, c), from a 6-DoF target: at each
    commanded point the attained orientation of the sample nearest to where each cycle crosses its normal
    plane, as the standard's angle deviations a - a_c, b - b_c, c - c_c (rotations about the base frame's
    x, y, z: iso9283.abc_deviation); AT_abc = the largest |mean| along the path, RT_abc = the largest 3 S."""
    devs = []
    for tr in trs:
        assert tr.rotations is not None
        x = crossings(spec.commanded, tr.positions, spec.tangents)  # (K, 3)
        ok = np.all(np.isfinite(x), axis=1)
        k = np.full(len(x), -1)
        k[ok] = np.argmin(np.linalg.norm(tr.positions[None] - x[ok][:, None], axis=2), axis=1)
        dev = np.full((len(x), 3), np.nan)
        dev[ok] = abc_deviation(tr.commanded_rotation, tr.rotations[k[ok]])
        devs.append(dev)
    d = np.stack(devs)  # (n, K, 3)
    ok = np.all(np.isfinite(d), axis=(0, 2))
    if not ok.any():
        return {}
    d = d[:, ok]
    at = np.abs(d.mean(axis=0)).max(axis=0)
    rt = 3.0 * np.std(d, axis=0, ddof=1).max(axis=0)
    return {"at_abc_deg": np.degrees(at).tolist(), "rt_abc_deg": np.degrees(rt).tolist()}


def _densified(tr: Traversal, factor: int = 4) -> FloatArray:
    """The attained path through its samples by a cubic spline in time, `factor` points per sample
    interval: a polyline through the samples alone would cut a circle's chords (at 150 mm/s and 50 Hz,
    3 mm apart on a 127 mm radius: 9 um inside), the spline's error is of the fourth order."""
    from scipy.interpolate import CubicSpline

    t = tr.times
    if len(t) < 4:
        return tr.positions
    dense = np.linspace(t[0], t[-1], factor * (len(t) - 1) + 1)
    out: FloatArray = CubicSpline(t, tr.positions, axis=0)(dense)
    return out


def _corner_path_characteristics(spec: PathSpec, paths: list[FloatArray]) -> PathCharacteristics:
    n = len(spec.commanded) // 2
    legs = [path_characteristics(spec.commanded[sl], paths, spec.tangents[sl])
            for sl in (slice(0, n - 2), slice(n + 2, None))]
    dev = np.concatenate([c.deviation for c in legs])
    rep = np.concatenate([c.repeatability for c in legs])
    used = np.zeros(len(spec.commanded), dtype=bool)  # the 4 points around the corner: its direction jump
    used[: n - 2] = np.asarray(legs[0].used, dtype=bool)
    used[n + 2:] = np.asarray(legs[1].used, dtype=bool)
    return PathCharacteristics(float(dev.max()), float(rep.max()), dev, rep, len(paths), used)


def _steady_speeds(spec: PathSpec, tr: Traversal) -> FloatArray:
    """Path speeds over the middle half of the linear path by arc length."""
    a, b = spec.commanded[0], spec.commanded[-1]
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    t, v = path_speeds(tr.times, tr.positions)
    x = np.stack([np.interp(t, tr.times, tr.positions[:, j]) for j in range(3)], axis=1)
    s = (x - a) @ u
    out: FloatArray = v[(s > 0.25 * length) & (s < 0.75 * length)]
    return out
