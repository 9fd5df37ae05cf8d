"""Read a recorded calibration campaign from a bag into core.calibration_data.CampaignData.

Topics: /hexapod/calibration/events (CalibrationEvent) and /tracker/measurements
(TrackerMeasurement, the valid and registered ones, base frame). The bag is read with rosbags'
AnyReader; a bag that AnyReader refuses (cut short by a crash: no metadata.yaml, no MCAP summary,
a torn last chunk; or damaged) is read record by record up to the damage, with the same rosbags
type store, and the result says so: the analysis then gives the results of the steps that are
complete in what is left.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.calibration_data import CampaignData, EventRecord, PointRecord, assemble_campaign
from hexapod_ros.core.orientation import quaternion_to_matrix

from .store import BagError, make_typestore, read_messages

EVENTS = "/hexapod/calibration/events"
MEASUREMENTS = "/tracker/measurements"
TOPICS = [EVENTS, MEASUREMENTS]


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def _records(messages: Iterator[tuple[str, int, Any]]) -> tuple[list[EventRecord], list[PointRecord], int]:
    events: list[EventRecord] = []
    points: list[PointRecord] = []
    n = 0
    for topic, _t, msg in messages:
        n += 1
        if topic == EVENTS:
            o = msg.commanded_pose.orientation
            q = np.array([o.x, o.y, o.z, o.w])
            rot = quaternion_to_matrix(q / np.linalg.norm(q)) if np.linalg.norm(q) > 0 else np.eye(3)
            pos = msg.commanded_pose.position
            events.append(EventRecord(_stamp(msg.header), str(msg.step), str(msg.event), int(msg.index),
                                      str(msg.message), np.array([pos.x, pos.y, pos.z]), np.asarray(rot).reshape(3, 3),
                                      np.asarray(msg.commanded_legs, dtype=np.float64)))
        elif topic == MEASUREMENTS and msg.valid and msg.registered:
            pb = msg.point_base
            points.append(PointRecord(_stamp(msg.header), str(msg.name), np.array([pb.x, pb.y, pb.z]),
                                      np.asarray(msg.covariance_base, dtype=np.float64).reshape(3, 3)))
    return events, points, n


def _stream_messages(path: Path) -> Iterator[tuple[str, int, Any]]:
    """Record-by-record MCAP read up to the first damaged record (CDR decoded by rosbags)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    store = make_typestore()
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files:
        raise BagError(f"no .mcap file in '{path}'")
    for f in files:
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel) and rec.schema_id in schemas:
                        channels[rec.id] = (rec.topic, schemas[rec.schema_id])
                    elif isinstance(rec, Message) and rec.channel_id in channels:
                        topic, typ = channels[rec.channel_id]
                        if topic in TOPICS:
                            yield topic, rec.log_time, store.deserialize_cdr(rec.data, typ)
            except (McapError, EOFError, ValueError, OSError, AssertionError, struct.error, KeyError, IndexError):
                return  # the damaged end: everything before it was delivered


def read_campaign(path: str | Path) -> CampaignData:
    """The campaign in a bag directory (or .mcap file); BagError when nothing readable is there."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag '{p}' does not exist")
    note = ""
    try:
        events, points, _n = _records(read_messages(p, TOPICS))
    except BagError as exc:
        events, points, n = _records(_stream_messages(p))
        if n == 0:
            raise BagError(f"bag '{p}' has no readable calibration events or tracker measurements ({exc})") from None
        note = (f"bag '{p}' is incomplete or damaged ({exc}); read {n} messages record by record up to the damage: "
                "results are those of the steps complete in them")
    if not events:
        raise BagError(f"bag '{p}' holds no calibration events ({EVENTS}): not a calibration campaign")
    data = assemble_campaign(events, points, str(p))
    if note:
        data.warnings.insert(0, note)
    return data
