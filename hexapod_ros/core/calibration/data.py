"""A calibration campaign as the offline analysis sees it: poses with what was commanded and what
the tracker measured there (base frame of the nests, SI units).

Built from two streams recorded in the bag (hexapod_ros.bag.campaign_reader): the calibration
node's events (a pose is `pose_reached`, then `measured`; a step `completed` or `failed`) and the
tracker measurements. A measurement belongs to the pose whose `pose_reached` .. `measured` window
holds its stamp; repeated measurements of one target at one pose are averaged with their
covariances.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hexapod_ros.core.types import FloatArray

#: the steps' names: the one place they are written (the calibration node's services and events, the CLI's --steps,
#: the operator console's buttons, the bag analysis all take them from here)
REGISTER_STATION = "register_station"  # the tracker station from the base nests
BASE_JOINTS = "base_joints"  # sweeps of every leg's lower body (paper §3.1)
PLATFORM_JOINTS = "platform_joints"  # platform rotations sweeping the upper rods (paper §3.2)
ACTUATORS = "actuators"  # all legs at 8, 50, 92 % of stroke
ACCURACY_CHECK = "accuracy_check"  # the validation poses
#: the identification step of a designed campaign (core.calibration.design): chosen poses, the reflectors measured
DESIGNED_STEP = "designed_poses"
POSE_TEST = "pose_test"  # ISO 9283 pose test (core.performance.pose_test)
PATH_TEST = "path_test"  # ISO 9283 path test (core.performance.path_test)

#: the calibration campaign's steps, in order
STEPS = (REGISTER_STATION, BASE_JOINTS, PLATFORM_JOINTS, ACTUATORS, ACCURACY_CHECK)
#: the paper's sweeps: the direct method's data
SWEEP_STEPS = (BASE_JOINTS, PLATFORM_JOINTS, ACTUATORS)
#: a designed campaign's steps, in order (`hexapod campaign --design optimal`)
DESIGNED_STEPS = (REGISTER_STATION, DESIGNED_STEP, ACCURACY_CHECK)
#: the steps of each design of campaign
CAMPAIGN_STEPS = {"paper": STEPS, "optimal": DESIGNED_STEPS}
#: the ISO 9283 steps the calibration node offers after the campaign's (pose test, path test)
ISO_STEPS = (POSE_TEST, PATH_TEST)
#: the steps the operator console offers as buttons: the paper's campaign's and a designed campaign's identification
CONSOLE_STEPS = (*STEPS, DESIGNED_STEP)
#: a calibrated model checked in the controller: registered, the validation poses measured again
VERIFY_STEPS = (REGISTER_STATION, ACCURACY_CHECK)
ALL_STEPS = (*STEPS, DESIGNED_STEP, *ISO_STEPS)
#: steps that need the tracker to follow the platform on the move (continuous mode)
TRACKING_STEPS = ISO_STEPS


#: a pose of a campaign: (step, index)
PoseKey = tuple[str, int]


@dataclass(frozen=True)
class EventRecord:
    stamp: float  # s
    step: str
    event: str  # started | pose_reached | measured | completed | failed
    index: int
    label: str
    commanded_position: FloatArray  # (3,) m
    commanded_rotation: FloatArray  # (3, 3)
    commanded_legs: FloatArray  # (6,) m, controller units


@dataclass(frozen=True)
class PointRecord:
    stamp: float  # s
    name: str
    point: FloatArray  # (3,) m, base frame
    covariance: FloatArray  # (3, 3) m^2
    source: str = ""  # the tracker's source: simulated | file | stream | continuous


@dataclass
class PoseData:
    step: str
    index: int
    label: str
    commanded_position: FloatArray  # (3,) m
    commanded_rotation: FloatArray  # (3, 3)
    commanded_legs: FloatArray  # (6,) m
    points: dict[str, FloatArray] = field(default_factory=dict)  # name -> (3,) m, base frame
    covariances: dict[str, FloatArray] = field(default_factory=dict)  # name -> (3, 3) m^2
    temperature_c: float = float("nan")  # the cell's temperature while measured, deg C (nan: not recorded)

    @property
    def key(self) -> PoseKey:
        """(step, index): unique within a campaign."""
        return (self.step, self.index)

    def has(self, names: list[str]) -> bool:
        return all(n in self.points for n in names)


@dataclass
class CampaignData:
    poses: list[PoseData]
    steps_completed: list[str]
    steps_failed: dict[str, str]  # step -> reason
    source: str = ""
    warnings: list[str] = field(default_factory=list)
    partial: bool = False  # read from a damaged or cut bag: some of what was recorded could not be read
    #: every event in time order, and the tracker's continuous-mode samples (paths, stabilisation), which
    #: belong to no measured pose
    events: list[EventRecord] = field(default_factory=list)
    continuous: list[PointRecord] = field(default_factory=list)
    #: step -> its drift check (the nests measured again at its end: max_mm, tolerance_mm, flagged), as recorded
    drift: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the cell's target layout as the run recorded it (register_station's summary; None: an older bag, the default)
    layout: dict[str, Any] | None = None

    def of_step(self, *steps: str) -> list[PoseData]:
        return [p for p in self.poses if p.step in steps]

    def drift_flagged(self) -> list[str]:
        """The steps whose drift check flagged them (their nests moved more than the tolerance)."""
        return [step for step, d in self.drift.items() if d.get("flagged")]

    def without_steps(self, steps: list[str], why: str) -> CampaignData:
        """The campaign with the poses of `steps` left out, and a warning saying so."""
        if not steps:
            return self
        kept = [p for p in self.poses if p.step not in steps]
        n = len(self.poses) - len(kept)
        return replace(self, poses=kept, warnings=[*self.warnings, f"left out {n} poses of {', '.join(steps)}: {why}"])


def assemble_campaign(events: list[EventRecord], points: list[PointRecord], source: str = "",
                      temperatures: tuple[FloatArray, FloatArray] | None = None) -> CampaignData:
    """Group measurements into the poses of the events (both lists in any order). The tracker's
    continuous-mode samples are kept apart (`CampaignData.continuous`), never averaged into a pose.
    temperatures: (stamps (K,) s, deg C (K,)) of the cell's temperature sensor; each pose gets the mean of
    the readings in its window, else the newest before it (none before: not recorded)."""
    t_stamps, t_values = (np.zeros(0), np.zeros(0)) if temperatures is None else temperatures
    order = np.argsort(t_stamps)
    t_stamps, t_values = np.asarray(t_stamps)[order], np.asarray(t_values)[order]
    events = sorted(events, key=lambda e: e.stamp)
    points = sorted(points, key=lambda p: p.stamp)
    continuous = [p for p in points if p.source == "continuous"]
    points = [p for p in points if p.source != "continuous"]
    stamps = np.array([p.stamp for p in points])
    poses: list[PoseData] = []
    completed: list[str] = []
    failed: dict[str, str] = {}
    warnings: list[str] = []
    open_pose: tuple[EventRecord, PoseData] | None = None
    drift: dict[str, dict[str, Any]] = {}
    layout: dict[str, Any] | None = None
    for ev in events:
        if ev.event == "pose_reached":
            open_pose = (ev, PoseData(ev.step, ev.index, ev.label, ev.commanded_position, ev.commanded_rotation,
                                      ev.commanded_legs))
        elif ev.event == "measured" and open_pose is not None and open_pose[1].step == ev.step \
                and open_pose[1].index == ev.index:
            start, pose = open_pose
            lo, hi = np.searchsorted(stamps, start.stamp, "left"), np.searchsorted(stamps, ev.stamp, "right")
            _average_into(pose, points[lo:hi])
            tlo, thi = np.searchsorted(t_stamps, start.stamp, "left"), np.searchsorted(t_stamps, ev.stamp, "right")
            if thi > tlo:
                pose.temperature_c = float(np.mean(t_values[tlo:thi]))
            elif tlo > 0:
                pose.temperature_c = float(t_values[tlo - 1])
            poses.append(pose)
            open_pose = None
        elif ev.event == "completed":
            completed.append(ev.step)
            failed.pop(ev.step, None)
            summary = _summary(ev.label)
            if isinstance(summary.get("drift"), dict):
                drift[ev.step] = summary["drift"]
            if ev.step == "register_station" and isinstance(summary.get("layout"), dict):
                layout = summary["layout"]
        elif ev.event == "failed":
            failed[ev.step] = ev.label
            if open_pose is not None and open_pose[1].step == ev.step:
                warnings.append(f"{ev.step}: pose {open_pose[1].index} was reached but not measured "
                                f"before the step failed ({ev.label})")
                open_pose = None
    return CampaignData(poses, completed, failed, source, warnings, events=events, continuous=continuous, drift=drift,
                        layout=layout)


def _summary(text: str) -> dict[str, Any]:
    """A step's summary (its `completed` event's JSON message), or {} when it is none."""
    try:
        out = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return {}
    return out if isinstance(out, dict) else {}


def _average_into(pose: PoseData, recs: list[PointRecord]) -> None:
    by_name: dict[str, list[PointRecord]] = {}
    for r in recs:
        if np.all(np.isfinite(r.point)):
            by_name.setdefault(r.name, []).append(r)
    for name, rs in by_name.items():
        if len(rs) == 1:
            pose.points[name], pose.covariances[name] = rs[0].point, rs[0].covariance
            continue
        # information-weighted mean of repeated measurements
        infos = [np.linalg.inv(r.covariance) if np.all(np.isfinite(r.covariance)) and np.linalg.det(r.covariance) > 0
                 else np.eye(3) / 1e-10 for r in rs]
        info = np.sum(infos, axis=0)
        cov = np.linalg.inv(info)
        pose.points[name] = cov @ np.sum([i @ r.point for i, r in zip(infos, rs, strict=True)], axis=0)
        pose.covariances[name] = cov
