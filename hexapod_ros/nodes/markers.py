"""visualization_msgs/MarkerArray of the hexapod (base, platform, legs coloured by stroke used) and of
the guard's envelope, for RViz or Foxglove. Frame: the base frame id given (default hexapod_base)."""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from hexapod_ros.core.model.display import platform_joints_in_base, stroke_colours, stroke_fraction
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry
from hexapod_ros.core.motion.guard import Envelope


def _pt(v: np.ndarray) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _marker(ns: str, mid: int, mtype: int, frame: str, stamp: Any) -> Marker:
    m = Marker()
    m.header.frame_id, m.header.stamp = frame, stamp
    m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
    m.pose.orientation.w = 1.0
    return m


def hexapod_markers(geometry: HexapodGeometry, position: np.ndarray, rotation: np.ndarray, lengths: np.ndarray,
                    frame: str, stamp: Any) -> MarkerArray:
    """Base polygon, platform polygon, six legs (cylinders as thick lines) coloured by stroke, and
    one text per leg with its length (mm) and stroke share (%)."""
    out = MarkerArray()
    a = geometry.base_joints
    b = platform_joints_in_base(geometry, position, rotation)
    for ns, pts, colour in (("base", a, (0.5, 0.5, 0.55)), ("platform", b, (0.2, 0.4, 0.9))):
        m = _marker(ns, 0, Marker.LINE_STRIP, frame, stamp)
        m.scale.x = 0.03
        m.color = ColorRGBA(r=colour[0], g=colour[1], b=colour[2], a=1.0)
        m.points = [_pt(p) for p in [*list(pts), pts[0]]]
        out.markers.append(m)
    frac = stroke_fraction(geometry, lengths)
    colours = stroke_colours(frac)
    legs = _marker("legs", 0, Marker.LINE_LIST, frame, stamp)
    legs.scale.x = 0.06
    for i in range(6):
        c = ColorRGBA(r=float(colours[i, 0]), g=float(colours[i, 1]), b=float(colours[i, 2]), a=1.0)
        legs.points += [_pt(a[i]), _pt(b[i])]
        legs.colors += [c, c]
        t = _marker("leg_labels", i, Marker.TEXT_VIEW_FACING, frame, stamp)
        mid = 0.5 * (a[i] + b[i])
        t.pose.position = _pt(mid)
        t.scale.z = 0.05
        t.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        t.text = f"{LEG_NAMES[i]} {lengths[i] * 1e3:.1f} mm ({100 * frac[i]:.0f} % stroke)"
        out.markers.append(t)
    out.markers.append(legs)
    return out


def envelope_markers(envelope: Envelope | None, frame: str, stamp: Any) -> MarkerArray:
    """The guard's envelope as a translucent cylinder (or a DELETE when there is none)."""
    out = MarkerArray()
    m = _marker("guard_envelope", 0, Marker.CYLINDER, frame, stamp)
    if envelope is None:
        m.action = Marker.DELETE
    else:
        m.pose.position.x, m.pose.position.y = float(envelope.centre_xy[0]), float(envelope.centre_xy[1])
        m.pose.position.z = 0.5 * (envelope.z_min + envelope.z_max)
        m.scale.x = m.scale.y = 2.0 * envelope.radius
        m.scale.z = envelope.z_max - envelope.z_min
        m.color = ColorRGBA(r=0.1, g=0.8, b=0.3, a=0.25)
        t = _marker("guard_envelope", 1, Marker.TEXT_VIEW_FACING, frame, stamp)
        t.pose.position.x, t.pose.position.y = m.pose.position.x, m.pose.position.y
        t.pose.position.z = envelope.z_max + 0.05
        t.scale.z = 0.05
        t.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        t.text = (f"guard envelope: r {envelope.radius * 1e3:.0f} mm, z {envelope.z_min * 1e3:.0f}..{envelope.z_max * 1e3:.0f}"
                  f" mm, tilt <= {np.degrees(envelope.max_tilt):.1f} deg")
        out.markers.append(t)
    out.markers.append(m)
    return out
