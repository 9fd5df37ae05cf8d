"""Cartesian path planning with jerk-limited (Ruckig) timing, checked in leg space.

Paths are planned for the tool centre point (TCP, the pivot) in the base frame. A pose is put in a
6-D chart q = (p, w): p the TCP position (m), w the rotation vector of R relative to the start
orientation R0 (R = R0 exp([w])). Geometry (all C1, with q'' = 0 where segments meet, so that
speed and acceleration are continuous through a blend):

  LINEAR          straight lines in q through the waypoints (the orientation turns on the geodesic
                  for the first segment and for rotations about one axis); corners are blended
                  within `blend_radius` by a quintic Bezier curve whose second derivative vanishes at
                  both ends (curvature-continuous, so the Cartesian jerk stays bounded); blend 0 stops
                  at each waypoint.
  CIRCULAR        waypoints in pairs (via, end): arcs through start, via, end; orientation linear in
                  w along each arc; the path stops between arcs.
  SPLINE          a natural cubic spline in q through all waypoints (chord-length knots): C2.
  POINT_TO_POINT  leg space: the six legs move synchronised on a straight line in leg space to each
                  waypoint's leg lengths (the fastest move, the TCP path is not a straight line);
                  stops at each waypoint.

Timing: each section is parameterised by u in [0, 1]; its u-velocity, acceleration and jerk limits
follow from the Cartesian limits (linear, angular) and the legs' velocity and acceleration limits,
through the derivatives of p, w and leg lengths along u (with a share of each limit kept for the
curvature terms). Ruckig computes the time-optimal jerk-limited profile of u per section,
state to state (the community edition: no intermediate waypoints). Look-ahead: junction velocities
come from a backward and forward pass, so that smooth junctions are passed at speed instead of
stopping. The timed path is then sampled at the servo rate and checked against every limit in
Cartesian space and leg space; if a sampled value exceeds a limit, the whole timing is slowed
(velocity by k, acceleration by k^2, jerk by k^3) and redone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np
import ruckig
from scipy.interpolate import CubicSpline

from hexapod_ros.core.errors import PlanningError
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_rotation_vector, rotation_vector_to_matrix
from hexapod_ros.core.model.rigid import Rigid, platform_to_tcp, tcp_to_platform
from hexapod_ros.core.types import FloatArray

MIN_BLEND = 1e-6  # m: a shorter corner blend is no blend (the corner is stopped at)


class PathType(IntEnum):
    POINT_TO_POINT = 0
    LINEAR = 1
    CIRCULAR = 2
    SPLINE = 3



@dataclass(frozen=True)
class MotionLimits:
    """Cartesian limits of the TCP and leg limits, SI. Defaults: a precision positioner's working
    speeds (50 mm/s, 0.1 rad/s), well inside the machine's abilities."""

    linear_velocity: float = 0.05  # m/s
    linear_acceleration: float = 0.25  # m/s^2
    linear_jerk: float = 2.5  # m/s^3
    angular_velocity: float = 0.1  # rad/s
    angular_acceleration: float = 0.5  # rad/s^2
    angular_jerk: float = 5.0  # rad/s^3
    leg_velocity: float = 0.1  # m/s
    leg_acceleration: float = 0.5  # m/s^2
    leg_jerk: float = 5.0  # m/s^3 (point-to-point moves)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PlanningError(f"limit {name} must be a finite positive number, got {v!r}")

    def scaled(self, k: float) -> MotionLimits:
        """Velocity limits times k, accelerations k^2, jerks k^3 (time scaling by 1/k)."""
        return MotionLimits(self.linear_velocity * k, self.linear_acceleration * k**2, self.linear_jerk * k**3,
                            self.angular_velocity * k, self.angular_acceleration * k**2, self.angular_jerk * k**3,
                            self.leg_velocity * k, self.leg_acceleration * k**2, self.leg_jerk * k**3)


# ------------------------------------------------------------------------------------------ sections
class Section(Protocol):
    """A piece of path, u in [0, 1]."""

    # q'' = 0 at that end and tangent-continuous with the neighbour: the junction may be passed at speed
    smooth_in: bool
    smooth_out: bool

    def derivatives(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """q, q', q'', q''' (N, 6) at u (N,)."""
        ...


@dataclass
class LineSection:
    q0: FloatArray
    q1: FloatArray
    smooth_in: bool = False
    smooth_out: bool = False

    def derivatives(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        d = self.q1 - self.q0
        z = np.zeros((u.size, 6))
        return self.q0 + u[:, None] * d, np.broadcast_to(d, (u.size, 6)).copy(), z, z.copy()


@dataclass
class BezierBlend:
    """Quintic Bezier with control points (6, 6): q''(0) = q''(1) = 0 when P0, P1, P2 and P3, P4, P5
    are equally spaced on the incoming and outgoing lines (curvature-continuous with the lines)."""

    ctrl: FloatArray
    smooth_in: bool = True
    smooth_out: bool = True

    def derivatives(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        out = []
        pts = self.ctrl
        for order in range(4):
            n = 5 - order
            if order:
                pts = (n + 1) * np.diff(pts, axis=0)
            basis = np.stack([math.comb(n, k) * u**k * (1 - u) ** (n - k) for k in range(n + 1)], axis=1)
            out.append(basis @ pts)
        return out[0], out[1], out[2], out[3]


@dataclass
class ArcSection:
    """Circular arc of the position through p0, pv, p1 (angle parameter), orientation linear in w."""

    centre: FloatArray
    e1: FloatArray
    e2: FloatArray
    radius: float
    angle: float
    w0: FloatArray
    w1: FloatArray
    smooth_in: bool = False
    smooth_out: bool = False

    def derivatives(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        a = self.angle
        c, s = np.cos(a * u)[:, None], np.sin(a * u)[:, None]
        r = self.radius
        q = np.empty((u.size, 6))
        d1 = np.empty_like(q)
        d2 = np.empty_like(q)
        d3 = np.empty_like(q)
        q[:, :3] = self.centre + r * (c * self.e1 + s * self.e2)
        d1[:, :3] = r * a * (-s * self.e1 + c * self.e2)
        d2[:, :3] = -r * a**2 * (c * self.e1 + s * self.e2)
        d3[:, :3] = r * a**3 * (s * self.e1 - c * self.e2)
        dw = self.w1 - self.w0
        q[:, 3:] = self.w0 + u[:, None] * dw
        d1[:, 3:] = dw
        d2[:, 3:] = 0.0
        d3[:, 3:] = 0.0
        return q, d1, d2, d3

    @staticmethod
    def through(q0: FloatArray, qv: FloatArray, q1: FloatArray, what: str) -> ArcSection:
        p0, pv, p1 = q0[:3], qv[:3], q1[:3]
        a, b = pv - p0, p1 - p0
        n = np.cross(a, b)
        nn = float(np.linalg.norm(n))
        la, lb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        if min(la, lb) < 1e-9 or nn < 1e-9 * la * lb:  # sine of the angle at the start below 1e-9
            raise PlanningError(f"{what}: start, via and end points are collinear or coincide; no circle through them")
        # circumcentre
        centre = p0 + (np.dot(a, a) * np.cross(b, n) + np.dot(b, b) * np.cross(n, a)) / (2 * nn**2)
        r = float(np.linalg.norm(p0 - centre))
        e1 = (p0 - centre) / r
        nz = n / nn
        e2 = np.cross(nz, e1)

        def ang(p: FloatArray) -> float:
            v = p - centre
            return float(np.mod(np.arctan2(np.dot(v, e2), np.dot(v, e1)), 2 * np.pi))

        return ArcSection(centre, e1, e2, r, ang(p1), q0[3:].copy(), q1[3:].copy())


@dataclass
class SplineSection:
    """One knot interval [u0, u1] of a cubic spline in the chart, local u in [0, 1]. Consecutive
    pieces share position, first and second derivatives (C2), so with the same global parameter
    speed and u'' = 0 at the knot the velocity and acceleration are continuous."""

    spline: CubicSpline
    u0: float
    u1: float
    smooth_in: bool = False
    smooth_out: bool = False

    def derivatives(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        s, h = self.spline, self.u1 - self.u0
        g = self.u0 + h * u
        return s(g), s(g, 1) * h, s(g, 2) * h**2, s(g, 3) * h**3


@dataclass
class LegSection:
    """Point-to-point: legs on a straight line in leg space from l0 to l1 (6,)."""

    l0: FloatArray
    l1: FloatArray
    smooth_in: bool = False
    smooth_out: bool = False


# ------------------------------------------------------------------------------------------ timing

def sample_times(duration: float, dt: float) -> FloatArray:
    """Sample times (N,) of a path of `duration` s at period dt: 0, dt, 2 dt, ..., and the end itself,
    strictly increasing. A duration within a millionth of a period above a grid point ends on that
    point (0.7 s at 10 ms is 71 samples, not 72 with the last two 1e-16 s apart: the driver refuses
    a segment whose times do not increase)."""
    m = max(math.ceil(duration / dt - 1e-6), 1 if duration > 0 else 0)
    times = np.arange(m + 1, dtype=np.float64) * dt
    times[-1] = duration
    return times

def profile_samples(traj: ruckig.Trajectory, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Position, velocity, acceleration, jerk (N,) of a 1-DoF Ruckig trajectory at times t (N,),
    evaluated from its seven constant-jerk phases in one vectorised pass."""
    prof = traj.profiles[0][0]
    tt = np.clip(t, 0.0, traj.duration)
    if prof.brake.duration > 0 or prof.accel.duration > 0:
        rows = np.array([np.concatenate([np.ravel(v) for v in traj.at_time(float(x))]) for x in tt])
        jerk = np.zeros(tt.size)
        return rows[:, 0], rows[:, 1], rows[:, 2], jerk
    durations = np.asarray(prof.t, dtype=np.float64)
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    k = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, 6)
    tau = tt - starts[k]
    j = np.asarray(prof.j)[k]
    a0 = np.asarray(prof.a)[k]
    v0 = np.asarray(prof.v)[k]
    p0 = np.asarray(prof.p)[k]
    pos = p0 + tau * (v0 + tau * (a0 / 2 + tau * j / 6))
    vel = v0 + tau * (a0 + tau * j / 2)
    acc = a0 + tau * j
    after = t > traj.duration
    if np.any(after):  # hold the final state (at rest by construction, or at the target velocity)
        vf = float(prof.v[-1])
        pos = np.where(after, float(prof.p[-1]) + vf * (t - traj.duration), pos)
        vel = np.where(after, vf, vel)
        acc = np.where(after, 0.0, acc)
        j = np.where(after, 0.0, j)
    return pos, vel, acc, j


def _ruckig_1d(p0: float, v0: float, a0: float, p1: float, v1: float, vmax: float, amax: float, jmax: float
               ) -> ruckig.Trajectory | None:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [p0], [v0], [a0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [p1], [v1], [0.0]
    if not all(math.isfinite(x) and x > 0 for x in (vmax, amax, jmax)):
        return None
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vmax], [amax], [jmax]
    traj = ruckig.Trajectory(1)
    try:
        res = otg.calculate(inp, traj)
    except (RuntimeError, ruckig.RuckigError):
        return None
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return None
    return traj


@dataclass
class _SectionTiming:
    section: Section | LegSection
    vmax: float
    amax: float
    jmax: float
    speed_in: float  # |q'| at u = 0 (for junction velocity conversion)
    speed_out: float  # |q'| at u = 1
    traj: ruckig.Trajectory | None = None
    t0: float = 0.0


@dataclass
class TimedPath:
    """A planned path sampled at the servo period `dt`: times (N,), TCP and platform poses, legs."""

    path_type: PathType
    dt: float
    times: FloatArray  # (N,) s from the start
    tcp_position: FloatArray  # (N, 3)
    tcp_rotation: FloatArray  # (N, 3, 3)
    platform_position: FloatArray  # (N, 3)
    platform_rotation: FloatArray  # (N, 3, 3)
    leg_lengths: FloatArray  # (N, 6)
    progress: FloatArray  # (N,) fraction of path (0..1)
    limits: MotionLimits
    slowdown: float  # final time-scaling factor applied (1 = limits as given)
    peaks: dict[str, float] = field(default_factory=dict)  # sampled peak values (SI), see check_limits
    _sections: list[_SectionTiming] = field(default_factory=list, repr=False)
    _ref_rotation: FloatArray = field(default_factory=lambda: np.eye(3), repr=False)

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def _chart(q: FloatArray, r0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Chart (N, 6) -> TCP position (N, 3), rotation (N, 3, 3)."""
    return q[:, :3], r0 @ rotation_vector_to_matrix(q[:, 3:])


#: a path whose every step (position m, rotation vector rad, from the start orientation) is below this has no
#: length: its goal is where the platform stands
ZERO_LENGTH = 1e-7


def path_points(start_p: FloatArray, start_r: FloatArray, way_p: FloatArray, way_r: FloatArray) -> FloatArray:
    """The path's points (K+1, 6): the start and each waypoint as position (m) and rotation vector (rad) of its
    orientation relative to the start's, from the start pose (3,), (3, 3) and waypoints (K, 3), (K, 3, 3)."""
    r0 = np.asarray(start_r, dtype=np.float64)
    way_p = np.asarray(way_p, dtype=np.float64).reshape(-1, 3)
    way_r = np.asarray(way_r, dtype=np.float64).reshape(-1, 3, 3)
    q_start = np.concatenate([np.asarray(start_p, dtype=np.float64), np.zeros(3)])
    q_way = np.concatenate([way_p, matrix_to_rotation_vector(np.swapaxes(r0, -1, -2)[None] @ way_r)], axis=1)
    out: FloatArray = np.vstack([q_start, q_way])
    return out


def is_zero_length(points: FloatArray) -> bool:
    """Every waypoint of `points` (K+1, 6) (path_points) equals the start: a goal already reached."""
    return bool(np.linalg.norm(np.diff(points, axis=0), axis=1).max() < ZERO_LENGTH)


class PathPlanner:
    """Plans timed TCP paths on one kinematic model. `dt` = servo period of the stream (s)."""

    def __init__(self, kin: Kinematics, dt: float = 0.001, tool: Rigid | None = None,
                 samples_per_section: int = 48) -> None:
        if not (math.isfinite(dt) and 1e-4 <= dt <= 0.01):
            raise PlanningError(f"servo period dt must be in [0.1, 10] ms, got {dt!r} s")
        self.kin = kin
        self.dt = dt
        self.tool = tool or Rigid()
        self.samples = samples_per_section

    # ---------------------------------------------------------------- public
    def plan(self, path_type: PathType, start_p: FloatArray, start_r: FloatArray, way_p: FloatArray,
             way_r: FloatArray, limits: MotionLimits, blend_radius: float = 0.0, max_slowdowns: int = 6) -> TimedPath:
        """Plan from the TCP start pose (3,), (3, 3) through waypoints (K, 3), (K, 3, 3) (TCP, base frame)."""
        way_p = np.asarray(way_p, dtype=np.float64).reshape(-1, 3)
        way_r = np.asarray(way_r, dtype=np.float64).reshape(-1, 3, 3)
        if way_p.shape[0] == 0:
            raise PlanningError("waypoints: at least one waypoint is needed")
        if not (np.all(np.isfinite(way_p)) and np.all(np.isfinite(way_r))):
            raise PlanningError("waypoints: positions and orientations must be finite")
        if not (math.isfinite(blend_radius) and blend_radius >= 0):
            raise PlanningError(f"blend_radius must be finite and >= 0 (m), got {blend_radius!r}")
        r0 = np.asarray(start_r, dtype=np.float64)
        pts = path_points(start_p, r0, way_p, way_r)
        angles = np.linalg.norm(pts[1:, 3:], axis=1)
        if np.any(angles > np.radians(170.0)):
            raise PlanningError(f"waypoints: orientation {np.degrees(angles.max()):.1f} deg from the start; "
                                "a path turns by at most 170 deg")
        if is_zero_length(pts):
            raise PlanningError("waypoints: zero-length path (every waypoint equals the start pose): a goal "
                                "already reached is no path (the planner node answers it at once)")
        sections = self._sections(path_type, pts, blend_radius, r0)
        k = 1.0
        for _ in range(max_slowdowns + 1):
            lim = limits.scaled(k)
            timed = self._time(path_type, sections, lim, r0)
            ratio = check_limits(timed, limits)
            timed.limits, timed.slowdown = limits, k
            if ratio <= 1.0 + 1e-3:
                return timed
            k /= ratio * 1.02
        raise PlanningError(f"the timed path still exceeds a limit by {100 * (ratio - 1):.1f} % after "
                            f"{max_slowdowns} slowdowns (peaks {timed.peaks})")

    def stop_from(self, path: TimedPath, t_stop: float, limits: MotionLimits | None = None) -> TimedPath:
        """A controlled stop along the path from time t_stop: the path's clock slows jerk-limited to
        rest (feed hold), so the platform stays on the validated path; checked against the limits."""
        lim = limits or path.limits
        vfast = max(path.peaks.get("linear_velocity", 0.0) / lim.linear_velocity,
                    path.peaks.get("angular_velocity", 0.0) / lim.angular_velocity,
                    path.peaks.get("leg_velocity", 0.0) / lim.leg_velocity, 1e-6)
        share = 0.5
        for _ in range(8):
            # clock rate s' goes 1 -> 0; |q_dot| s'' <= share * a_lim with |q_dot| <= vfast * v_lim
            a_tau = share * min(lim.linear_acceleration / lim.linear_velocity, lim.angular_acceleration /
                                lim.angular_velocity, lim.leg_acceleration / lim.leg_velocity) / vfast
            j_tau = share * min(lim.linear_jerk / lim.linear_velocity, lim.angular_jerk / lim.angular_velocity) / vfast
            otg = ruckig.Ruckig(1)
            inp = ruckig.InputParameter(1)
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.current_position, inp.current_velocity, inp.current_acceleration = [t_stop], [1.0], [0.0]
            inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0], [a_tau], [j_tau]
            warp = ruckig.Trajectory(1)
            otg.calculate(inp, warp)
            n = math.ceil(warp.duration / self.dt) + 1
            t = np.arange(n) * self.dt
            tau, _, _, _ = profile_samples(warp, t)
            tau = np.asarray(np.minimum(tau, path.duration), dtype=np.float64)
            stop = self._evaluate(path, tau)
            stop.times = t
            ratio = check_limits(stop, lim)
            if ratio <= 1.0 + 1e-3:
                return stop
            share /= ratio * 1.1
        return stop

    # ---------------------------------------------------------------- geometry
    def _sections(self, path_type: PathType, pts: FloatArray, blend: float, r0: FloatArray
                  ) -> list[Section | LegSection]:
        if path_type == PathType.POINT_TO_POINT:
            legs = []
            for q in pts:
                p, r = _chart(q[None], r0)
                pp, rp = tcp_to_platform(p, r, self.tool)
                legs.append(self.kin.leg_lengths(pp, rp)[0])
            return [LegSection(legs[k], legs[k + 1]) for k in range(len(legs) - 1)
                    if np.max(np.abs(legs[k + 1] - legs[k])) > 1e-9]
        if path_type == PathType.LINEAR:
            keep = [pts[0]]
            for q in pts[1:]:
                if np.linalg.norm(q - keep[-1]) > 1e-9:
                    keep.append(q)
            return _blended_polyline(np.array(keep), blend)
        if path_type == PathType.CIRCULAR:
            if (len(pts) - 1) % 2:
                raise PlanningError(f"waypoints: a CIRCULAR path takes (via, end) pairs; got {len(pts) - 1} waypoints")
            return [ArcSection.through(pts[k], pts[k + 1], pts[k + 2], f"arc {k // 2 + 1}")
                    for k in range(0, len(pts) - 1, 2)]
        if path_type == PathType.SPLINE:
            chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            if np.any(np.diff(chord) < 1e-9):
                raise PlanningError("waypoints: consecutive SPLINE waypoints coincide")
            knots = chord / chord[-1]
            if len(pts) == 2:
                return [LineSection(pts[0], pts[1])]
            spline = CubicSpline(knots, pts, bc_type="natural")
            m = len(knots) - 1
            return [SplineSection(spline, float(knots[k]), float(knots[k + 1]), smooth_in=k > 0, smooth_out=k < m - 1)
                    for k in range(m)]
        raise PlanningError(f"path_type: unknown value {int(path_type)}")

    def _leg_derivatives(self, q: FloatArray, dq: FloatArray, d2q: FloatArray, r0: FloatArray
                         ) -> tuple[FloatArray, FloatArray]:
        """|L'|_inf and |L''|_inf (N,) along u by finite differences of IK in the chart."""
        h = 1e-4
        qs = np.concatenate([q - h * dq, q, q + h * dq + 0.5 * h * h * d2q * 0])
        p, r = _chart(qs, r0)
        pp, rp = tcp_to_platform(p, r, self.tool)
        legs = self.kin.leg_lengths(pp, rp).reshape(3, q.shape[0], 6)
        d1 = (legs[2] - legs[0]) / (2 * h)
        d2 = (legs[2] - 2 * legs[1] + legs[0]) / (h * h)
        return np.max(np.abs(d1), axis=1), np.max(np.abs(d2), axis=1)

    def _section_limits(self, sec: Section | LegSection, lim: MotionLimits, r0: FloatArray,
                        ends: tuple[FloatArray, FloatArray] | None = None) -> _SectionTiming:
        """Constant u-limits (velocity, acceleration, jerk) of a section under which every Cartesian
        and leg limit holds along it: with D1, D2, D3 the largest norms of the first, second and third
        u-derivatives of a quantity, its velocity is at most D1 u', its acceleration D1 u'' + D2 u'^2,
        its jerk D1 u''' + 3 D2 u' u'' + D3 u'^3."""
        tiny = 1e-12
        if isinstance(sec, LegSection):
            d = float(np.max(np.abs(sec.l1 - sec.l0)))
            vmax, amax, jmax = lim.leg_velocity / d, lim.leg_acceleration / d, lim.leg_jerk / d
            if ends is not None:  # TCP twist per unit u from the Jacobian at both ends
                for p, r in zip(*ends, strict=True):
                    twist = np.linalg.solve(self.kin.jacobian(p, r)[0], sec.l1 - sec.l0)
                    vp = float(np.linalg.norm(twist[:3] + np.cross(twist[3:], r @ self.tool.translation)))
                    vw = float(np.linalg.norm(twist[3:]))
                    vmax = min(vmax, lim.linear_velocity / max(vp, tiny), lim.angular_velocity / max(vw, tiny))
                    amax = min(amax, 0.7 * lim.linear_acceleration / max(vp, tiny),
                               0.7 * lim.angular_acceleration / max(vw, tiny))
                    jmax = min(jmax, 0.5 * lim.linear_jerk / max(vp, tiny), 0.5 * lim.angular_jerk / max(vw, tiny))
            return _SectionTiming(sec, vmax, amax, jmax, d, d)
        u = np.linspace(0.0, 1.0, self.samples)
        q, d1, d2, d3 = sec.derivatives(u)
        n = np.linalg.norm
        l1, l2 = self._leg_derivatives(q, d1, d2, r0)
        # (limit v, a, j, D1, D2, D3) per quantity; legs have no jerk limit on Cartesian paths
        rows = [(lim.linear_velocity, lim.linear_acceleration, lim.linear_jerk, float(n(d1[:, :3], axis=1).max()),
                 float(n(d2[:, :3], axis=1).max()), float(n(d3[:, :3], axis=1).max())),
                (lim.angular_velocity, lim.angular_acceleration, lim.angular_jerk, float(n(d1[:, 3:], axis=1).max()),
                 float(n(d2[:, 3:], axis=1).max()), float(n(d3[:, 3:], axis=1).max())),
                (lim.leg_velocity, lim.leg_acceleration, math.inf, float(l1.max()), float(l2.max()), 0.0)]
        # velocity: the limits themselves, half of each acceleration for the curvature term, a quarter
        # of each jerk for the D3 term; acceleration: what is left, and at most J / (6 D2 u'); jerk:
        # what is left then (at least a quarter of each jerk limit, so every limit stays positive)
        vmax = min(v / max(e1, tiny) for v, _, _, e1, _, _ in rows)
        for _, a, j, _, e2, e3 in rows:
            if e2 > tiny:
                vmax = min(vmax, math.sqrt(0.5 * a / e2))
            if e3 > tiny and math.isfinite(j):
                vmax = min(vmax, (0.25 * j / e3) ** (1 / 3))
        amax = min((a - e2 * vmax**2) / max(e1, tiny) for _, a, _, e1, e2, _ in rows)
        for _, _, j, _, e2, _ in rows:
            if e2 > tiny and math.isfinite(j):
                amax = min(amax, j / (6 * e2 * vmax))
        jmax = min((j - 3 * e2 * vmax * amax - e3 * vmax**3) / max(e1, tiny)
                   for _, _, j, e1, e2, e3 in rows if math.isfinite(j))
        return _SectionTiming(sec, vmax, amax, jmax, float(np.linalg.norm(d1[0])), float(np.linalg.norm(d1[-1])))

    def _leg_section_ends(self, sec: Section | LegSection) -> tuple[FloatArray, FloatArray] | None:
        """Platform poses (2, 3), (2, 3, 3) at both ends of a point-to-point section."""
        if not isinstance(sec, LegSection):
            return None
        pp, rp = self._forward_chain(np.stack([sec.l0, 0.5 * (sec.l0 + sec.l1), sec.l1]))
        return pp[[0, 2]], rp[[0, 2]]

    # ---------------------------------------------------------------- timing
    def _time(self, path_type: PathType, sections: list[Section | LegSection], lim: MotionLimits,
              r0: FloatArray) -> TimedPath:
        st = [self._section_limits(s, lim, r0, self._leg_section_ends(s)) for s in sections]
        m = len(st)
        # junction velocities in chart speed |q_dot| (continuous through smooth junctions)
        vj = np.zeros(m + 1)
        for k in range(1, m):
            a, b = st[k - 1], st[k]
            if a.section.smooth_out and b.section.smooth_in:
                vj[k] = min(a.vmax * a.speed_out, b.vmax * b.speed_in)
        for _attempt in range(12):
            # backward / forward passes: reachable with half the acceleration over a section
            for k in range(m - 1, -1, -1):
                cap = st[k].speed_in * math.sqrt(max((vj[k + 1] / max(st[k].speed_out, 1e-12)) ** 2 + st[k].amax, 0.0))
                vj[k] = min(vj[k], cap)
            for k in range(m):
                cap = st[k].speed_out * math.sqrt(max((vj[k] / max(st[k].speed_in, 1e-12)) ** 2 + st[k].amax, 0.0))
                vj[k + 1] = min(vj[k + 1], cap)
            failed = []
            t0 = 0.0
            for k, s in enumerate(st):
                v0 = vj[k] / max(s.speed_in, 1e-12)
                v1 = vj[k + 1] / max(s.speed_out, 1e-12)
                traj = _ruckig_1d(0.0, min(v0, s.vmax), 0.0, 1.0, min(v1, s.vmax), s.vmax, s.amax, s.jmax)
                if traj is None or traj.position_extrema[0].min < -1e-9 or traj.position_extrema[0].max > 1 + 1e-9:
                    failed.append(k)
                    continue
                s.traj, s.t0 = traj, t0
                t0 += traj.duration
            if not failed:
                break
            for k in failed:
                vj[k] *= 0.5
                vj[k + 1] *= 0.5
                if _attempt >= 10:
                    vj[k] = vj[k + 1] = 0.0
        else:
            raise PlanningError("timing failed: no jerk-limited profile for a section even from rest")
        times = sample_times(t0, self.dt)
        dummy = TimedPath(path_type, self.dt, times, np.empty((0, 3)), np.empty((0, 3, 3)), np.empty((0, 3)),
                          np.empty((0, 3, 3)), np.empty((0, 6)), np.empty(0), lim, 1.0, {}, st, r0)
        return self._evaluate(dummy, times)

    def _evaluate(self, path: TimedPath, times: FloatArray) -> TimedPath:
        """Sample a timed path at times (N,) (s from its start)."""
        st, r0 = path._sections, path._ref_rotation
        starts = np.array([s.t0 for s in st])
        idx = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(st) - 1)
        n = times.size
        total = len(st)
        progress = np.zeros(n)
        leg_space = isinstance(st[0].section, LegSection)
        values = np.zeros((n, 6))  # leg lengths (point-to-point) or the pose chart q (Cartesian paths)
        for k, s in enumerate(st):
            sel = idx == k
            if not np.any(sel):
                continue
            assert s.traj is not None
            u = np.clip(profile_samples(s.traj, times[sel] - s.t0)[0], 0.0, 1.0)
            sec = s.section
            if isinstance(sec, LegSection):
                values[sel] = sec.l0 + u[:, None] * (sec.l1 - sec.l0)
            else:
                values[sel] = sec.derivatives(u)[0]
            progress[sel] = (k + u) / total
        if leg_space:
            legs = values
            pp, rp = self._forward_chain(legs)
            tp, tr = platform_to_tcp(pp, rp, self.tool)
        else:
            tp, tr = _chart(values, r0)
            pp, rp = tcp_to_platform(tp, tr, self.tool)
            legs = self.kin.leg_lengths(pp, rp)
        return TimedPath(path.path_type, self.dt, times, tp, tr, pp, rp, legs, progress, path.limits, path.slowdown,
                         {}, st, r0)

    def _forward_chain(self, legs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Platform poses of leg lengths (N, 6) along a continuous move: FK of a coarse subset
        chained from home, then every sample seeded from its nearest coarse neighbour."""
        kin = self.kin
        n = legs.shape[0]
        stride = max(1, n // 200)
        coarse = np.arange(0, n, stride)
        cp = np.zeros((coarse.size, 3))
        cr = np.zeros((coarse.size, 3, 3))
        p, r = kin.home_position, kin.home_rotation
        for j, i in enumerate(coarse):
            fk = kin.forward(legs[i], p, r, check_stroke=False)
            if not fk.success[0]:
                raise PlanningError(f"point-to-point: no pose for the leg lengths at sample {i} ({fk.message(0)})")
            p, r = fk.position[0], fk.rotation[0]
            cp[j], cr[j] = p, r
        near = np.minimum(np.round(np.arange(n) / stride).astype(int), coarse.size - 1)
        fk = kin.forward(legs, cp[near], cr[near], check_stroke=False)
        if not np.all(fk.success):
            bad = int(np.flatnonzero(~fk.success)[0])
            raise PlanningError(f"point-to-point: no pose for the leg lengths at sample {bad} ({fk.message(bad)})")
        return fk.position, fk.rotation


def _blended_polyline(pts: FloatArray, blend: float) -> list[Section | LegSection]:
    """Lines through pts (K, 6) with quintic blends of up to `blend` (chart metric) at the corners;
    collinear corners are passed at speed, reversals and unblended corners stop."""
    m = len(pts) - 1
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=1)
    tang = seg / length[:, None]
    d = np.zeros(m + 1)  # blend distance at each interior corner
    smooth = np.zeros(m + 1, dtype=bool)  # corner passed without stopping
    for k in range(1, m):
        cosang = float(np.dot(tang[k - 1], tang[k]))
        if cosang > 1 - 1e-12:
            smooth[k] = True  # collinear: no corner
        elif blend >= MIN_BLEND and cosang > -1 + 1e-9:
            d[k] = min(blend, 0.4 * length[k - 1], 0.4 * length[k])
            smooth[k] = d[k] >= MIN_BLEND
    out: list[Section | LegSection] = []
    start = pts[0]
    for k in range(m):
        end = pts[k + 1] - tang[k] * d[k + 1]
        if np.linalg.norm(end - start) > 1e-12:
            out.append(LineSection(start.copy(), end, smooth_in=bool(smooth[k]), smooth_out=bool(smooth[k + 1])))
        if d[k + 1] >= MIN_BLEND:
            c, t1, t2, dd = pts[k + 1], tang[k], tang[k + 1], d[k + 1]
            # equally spaced control points on each line (2d/5 apart): q'' = 0 at both ends, and the
            # speed along the blend stays nearly uniform (exactly so for a straight continuation)
            ctrl = np.array([c - dd * t1, c - 0.6 * dd * t1, c - 0.2 * dd * t1,
                             c + 0.2 * dd * t2, c + 0.6 * dd * t2, c + dd * t2])
            out.append(BezierBlend(ctrl))
            start = c + dd * t2
        else:
            start = pts[k + 1]
    return out


def check_limits(path: TimedPath, limits: MotionLimits) -> float:
    """Largest ratio (sampled value / limit) over the path, with velocity ratios as they are,
    acceleration ratios as sqrt and jerk ratios as cube roots (the time-scaling needed), and the
    peaks recorded in path.peaks (SI). Translation by central differences of the sampled TCP
    positions, rotation by the sampled relative rotations, legs by differences of leg lengths."""
    dt = path.dt
    p, r, legs = path.tcp_position, path.tcp_rotation, path.leg_lengths
    if p.shape[0] < 4:
        return 0.0
    v = np.diff(p, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    w = matrix_to_rotation_vector(np.swapaxes(r[:-1], -1, -2) @ r[1:]) / dt
    wa = np.diff(w, axis=0) / dt
    lv = np.diff(legs, axis=0) / dt
    la = np.diff(lv, axis=0) / dt
    n = np.linalg.norm
    peaks = {
        "linear_velocity": float(n(v, axis=1).max()),
        "linear_acceleration": float(n(a, axis=1).max()),
        "linear_jerk": float(n(j, axis=1).max()),
        "angular_velocity": float(n(w, axis=1).max()),
        "angular_acceleration": float(n(wa, axis=1).max()),
        "leg_velocity": float(np.abs(lv).max()),
        "leg_acceleration": float(np.abs(la).max()),
    }
    path.peaks = peaks
    ratios = [peaks["linear_velocity"] / limits.linear_velocity,
              math.sqrt(peaks["linear_acceleration"] / limits.linear_acceleration),
              (peaks["linear_jerk"] / limits.linear_jerk) ** (1 / 3),
              peaks["angular_velocity"] / limits.angular_velocity,
              math.sqrt(peaks["angular_acceleration"] / limits.angular_acceleration),
              peaks["leg_velocity"] / limits.leg_velocity,
              math.sqrt(peaks["leg_acceleration"] / limits.leg_acceleration)]
    return float(max(ratios))


def path_twists(path: TimedPath) -> FloatArray:
    """Platform twists (N, 6) = [v of P, omega] (base frame) along a sampled path, by central differences
    of the samples (second order), the first and last sample at rest. Consecutive samples then agree
    with their velocities to O(dt^3 * jerk) (the trapezoid rule the driver checks), micrometres below
    its tolerance at 100 Hz."""
    p, r, t = path.platform_position, path.platform_rotation, path.times
    n = t.size
    out = np.zeros((n, 6))
    if n < 2:
        return out
    out[:, :3] = np.gradient(p, t, axis=0) if n > 2 else (p[1] - p[0]) / (t[1] - t[0])
    if n > 2:
        w = matrix_to_rotation_vector(r[2:] @ np.swapaxes(r[:-2], -1, -2)) / (t[2:] - t[:-2])[:, None]
        out[1:-1, 3:] = w
    out[0, 3:] = matrix_to_rotation_vector(r[1] @ r[0].T) / (t[1] - t[0])
    out[-1, 3:] = matrix_to_rotation_vector(r[-1] @ r[-2].T) / (t[-1] - t[-2])
    # every planned path and every stop starts and ends at rest: say so exactly (a stop's first sample,
    # which moves at the interrupted path's speed, is set by the caller)
    out[0] = 0.0
    out[-1] = 0.0
    return out
