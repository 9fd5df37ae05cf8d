"""Read a recorded calibration campaign from a bag into core.calibration.data.CampaignData.

Topics: /hexapod/calibration/events (CalibrationEvent), /tracker/measurements
(TrackerMeasurement, the valid and registered ones, base frame) and /hexapod/cell_temperature
(sensor_msgs/Temperature, each pose's cell temperature; optional). The bag is read chunk by chunk
(bag.mcap_scan: every whole chunk whose CRC holds, wherever the damage is; a cut bag up to the cut)
and decoded with rosbags' type store; what could not be read is named in the result's warnings and
sets `partial`: the analysis then gives the results of the steps that are complete in what is left.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import names
from hexapod_ros.core.calibration.data import CampaignData, EventRecord, PointRecord, assemble_campaign
from hexapod_ros.core.errors import BagError, McapScanError
from hexapod_ros.core.model.orientation import quaternion_to_matrix
from hexapod_ros.core.stamps import join_seconds

from .mcap_scan import ChunkNote, scan_bag
from .store import make_typestore

#: the campaign's topics, in the root namespace; a cell run in a namespace records them under it
EVENTS = names.absolute(names.CALIBRATION_EVENTS)
MEASUREMENTS = names.absolute(names.TRACKER_MEASUREMENTS)
TEMPERATURE = names.absolute(names.CELL_TEMPERATURE)  # sensor_msgs/Temperature: each pose's cell temperature
TOPICS = [EVENTS, MEASUREMENTS, TEMPERATURE]


def campaign_topic(topic: str) -> str:
    """EVENTS, MEASUREMENTS or TEMPERATURE for their names in any namespace ('/cell_a/tracker/measurements'),
    else ''."""
    return next((t for t in TOPICS if topic == t or topic.endswith(t)), "")


def _stamp(header: Any) -> float:
    return join_seconds(header.stamp.sec, header.stamp.nanosec)


def _records(messages: Iterator[tuple[str, int, Any]]
             ) -> tuple[list[EventRecord], list[PointRecord], list[tuple[float, float]], int]:
    events: list[EventRecord] = []
    points: list[PointRecord] = []
    temperatures: list[tuple[float, float]] = []
    n = 0
    for topic, _t, msg in messages:
        kind = campaign_topic(topic)
        if kind == TEMPERATURE:
            if np.isfinite(msg.temperature):
                temperatures.append((_stamp(msg.header), float(msg.temperature)))
            continue
        n += 1
        if kind == EVENTS:
            o = msg.commanded_pose.orientation
            q = np.array([o.x, o.y, o.z, o.w])
            rot = quaternion_to_matrix(q / np.linalg.norm(q)) if np.linalg.norm(q) > 0 else np.eye(3)
            pos = msg.commanded_pose.position
            events.append(EventRecord(_stamp(msg.header), str(msg.step), str(msg.event), int(msg.index),
                                      str(msg.message), np.array([pos.x, pos.y, pos.z]), np.asarray(rot).reshape(3, 3),
                                      np.asarray(msg.commanded_legs, dtype=np.float64)))
        elif kind == MEASUREMENTS and msg.valid and msg.registered:
            pb = msg.point_base
            points.append(PointRecord(_stamp(msg.header), str(msg.name), np.array([pb.x, pb.y, pb.z]),
                                      np.asarray(msg.covariance_base, dtype=np.float64).reshape(3, 3),
                                      str(msg.source)))
    return events, points, temperatures, n


def _scanned_messages(path: Path) -> tuple[list[tuple[str, int, Any]], list[str], list[str]]:
    """The campaign topics' messages of every whole chunk (bag.mcap_scan), decoded by rosbags' type
    store; a chunk with a message that does not decode is dropped whole. Returns the messages in log
    time order, the notes on what could not be read (empty for an intact bag) and other notes."""
    store = make_typestore()
    decoded: list[tuple[int, str, int, Any]] = []
    notes: list[str] = []
    info: list[str] = []
    try:
        for raw, report in scan_bag(path):
            bad: dict[int, str] = {}
            for m in raw:
                if not campaign_topic(m.topic) or m.chunk_offset in bad:
                    continue
                try:
                    decoded.append((m.chunk_offset, m.topic, m.log_time, store.deserialize_cdr(m.data, m.msgtype)))
                except Exception as exc:  # rosbags raises several types for malformed CDR
                    bad[m.chunk_offset] = f"a {m.topic} message does not decode ({type(exc).__name__}: {exc})"
            if bad:
                report.undecodable = [ChunkNote(off, why) for off, why in bad.items()]
                decoded = [d for d in decoded if d[0] not in bad]
            if report.damaged:
                notes.append(report.describe())
            elif report.chunks_without_crc:
                info.append(f"{report.file}: {report.chunks_without_crc} chunks carry no CRC (a bag written before "
                             "chunk CRCs): damage inside them cannot be detected")
    except McapScanError as exc:
        raise BagError(f"bag '{path}' has no readable calibration events or tracker measurements ({exc})") from None
    return [(t, lt, msg) for _off, t, lt, msg in decoded], notes, info


def read_campaign(path: str | Path) -> CampaignData:
    """The campaign in a bag directory (or .mcap file); BagError when nothing readable is there. A
    damaged or cut bag gives what its whole chunks hold, `partial` set and the damage in `warnings`."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag '{p}' does not exist")
    messages, notes, info = _scanned_messages(p)
    events, points, temperatures, n = _records(iter(messages))
    if n == 0:
        why = "; ".join(notes) or "no messages on the campaign topics"
        raise BagError(f"bag '{p}' has no readable calibration events or tracker measurements ({why})")
    if not events:
        raise BagError(f"bag '{p}' holds no calibration events ({EVENTS}): not a calibration campaign")
    temps = np.array(temperatures, dtype=np.float64).reshape(-1, 2)
    data = assemble_campaign(events, points, str(p), (temps[:, 0], temps[:, 1]) if len(temps) else None)
    data.warnings[:0] = info
    if notes:
        data.partial = True
        data.warnings.insert(0, f"bag '{p}' is damaged or incomplete; results are those of the steps complete in "
                                f"what could be read: {'; '.join(notes)}")
    return data
