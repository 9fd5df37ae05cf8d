"""The ISO 9283 pose test on the cell (issue 16, issue 29): where the test poses are, in what order the cell
visits them, and the pose characteristics of what the tracker measured there.

Poses: P1..P5 of §6.8 (`iso9283.cube_test_positions`) in the largest cube the workspace holds at the
work orientation (`cube.inscribed_cube`, the level platform), shrunk until the guard passes all five
(its envelope and margins are the cell's, not the geometry's). Each cycle visits P1 -> P5 -> P4 -> P3
-> P2, every cycle the same way round, from P2 before the first (LEAD_IN), so that each pose is
approached from one direction and RP keeps the drives' lost motion out, as the standard does.
(`alternate` turns every second cycle the other way round, P1 -> P2 -> ... -> P5: not the standard's
cycle, for a cell used in every direction.) A pose's label is "P<k> cycle <c>".

The direction effect is its own characteristic, vAP (§7.3): after the cycles, each of P1, P2 and P4 (the
poses the standard's table of tests gives vAP at) is approached `direction_cycles` times from each of three
orthogonal directions, along +x, +y and +z of the base frame from `approach_distance` before it (the
approach pose is moved to, not measured). Those poses' labels are
"P<k> from <x|y|z> cycle <c>"; they count for vAP only, never for AP and RP.

Analysis: at each measured pose the platform pose from the three reflectors, in a model's frames (the
nest frame through the model's base frame, the model's reflector coordinates: the calibration's
metrology), against the commanded pose; per test pose the barycentre, AP, RP (`iso9283.
pose_characteristics`), vAP (`iso9283.multidirectional_variation`) and the drift of AP and RP over the
run (`iso9283.pose_drift`). Orientation figures are the standard's a, b, c (rotations about the base
frame's x, y, z).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.campaign import CampaignPoses
from hexapod_ros.core.calibration.data import POSE_TEST, CampaignData, PointRecord
from hexapod_ros.core.errors import CalibrationError, RequestError
from hexapod_ros.core.metrology.targets import REFLECTORS
from hexapod_ros.core.model.calibrated_model import CalibratedModel
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.model.rigid import fit_rigid_batch
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.performance.iso9283 import (
    DistanceCharacteristics,
    PoseCharacteristics,
    abc_deviation,
    cube_test_positions,
    distance_characteristics,
    multidirectional_variation,
    pose_characteristics,
    stabilisation,
)
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.cube import inscribed_cube

STEP = POSE_TEST
POSES = ("P1", "P2", "P3", "P4", "P5")
#: §7.4: the distance characteristics between these two (the cube's diagonal through P1)
DISTANCE_POSES = ("P2", "P4")
#: §7.2.1: the cycle's order
CYCLE = ("P1", "P5", "P4", "P3", "P2")
LABEL = re.compile(r"^(P[1-5]) cycle (\d+)$")
#: §7.3: the three orthogonal approach directions (base frame axes), the poses the standard's table of tests
#: measures vAP at, and a directional pose's label
DIRECTIONS = ("x", "y", "z")
VAP_POSES = ("P1", "P2", "P4")
DIRECTION_LABEL = re.compile(r"^(P[1-5]) from ([xyz]) cycle (\d+)$")
#: the pose the test starts from, moved to before the first cycle and not measured: P2, the cycle's last,
#: so that the first approach to P1 comes from where every later one does
LEAD_IN = "lead-in: P2 before cycle 1"
#: how far before the pose each directional approach starts, m
APPROACH_DISTANCE = 0.02


@dataclass(frozen=True)
class IsoTestCube:
    centre: FloatArray  # (3,) m, base frame
    side: float  # m
    positions: FloatArray  # (5, 3) P1..P5, m
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))  # (3, 3): the test orientation


#: the largest tilt of a tilted test cube, rad (the 5000E's certified tilt cone is far below 45 deg)
MAX_TEST_TILT = np.radians(45.0)


def check_test_tilt(tilt: float, azimuth: float) -> None:
    """RequestError unless tilt (rad) is in [0, MAX_TEST_TILT] and azimuth (rad) is finite."""
    if not (math.isfinite(tilt) and 0.0 <= tilt <= MAX_TEST_TILT and math.isfinite(azimuth)):
        raise RequestError(f"the test cube's tilt must be in [0, {np.degrees(MAX_TEST_TILT):.0f}] deg and its azimuth "
                           f"finite, got tilt {np.degrees(tilt)} deg, azimuth {np.degrees(azimuth)} deg")


def tilted_work_orientation(guard: Guard, tilt: float = 0.0, azimuth: float = 0.0) -> FloatArray:
    """(3, 3): the work orientation (the model's home rotation, level on the 5000E) tilted by `tilt`
    about the horizontal axis at `azimuth` (rad; T&T angles with zero torsion, eq. (1))."""
    check_test_tilt(tilt, azimuth)
    return np.asarray(tt_to_matrix(azimuth, tilt, 0.0).reshape(3, 3) @ guard.kin.home_rotation)


def iso_test_cube(guard: Guard, shrink: float = 0.95, min_side: float = 0.01,
                  rotation: FloatArray | None = None) -> IsoTestCube:
    """The largest cube at the work orientation (or `rotation` (3, 3), a tilted one), shrunk by `shrink`
    until the guard passes P1..P5 there."""
    kin = guard.kin
    r = kin.home_rotation if rotation is None else np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    cube = inscribed_cube(kin.geometry, 0.0, kin.home_position, rotation=r)
    side = cube.side
    rot = np.repeat(r[None], 5, axis=0)
    while side >= min_side:
        pts = cube_test_positions(cube.centre, side)
        if bool(np.all(guard.check(pts, rot).ok)):
            return IsoTestCube(cube.centre.copy(), float(side), pts, r.copy())
        side *= shrink
    raise CalibrationError(f"no test cube of {min_side * 1e3:.0f} mm or more passes the guard at "
                           f"{np.round(cube.centre * 1e3, 1).tolist()} mm")


def cycle_order(cycles: int, alternate: bool = False) -> list[str]:
    """The poses' names in visiting order: P1 P5 P4 P3 P2 each cycle (§7.2.1, the default); with `alternate`
    (not the standard's), every second cycle the other way round (P1 P2 P3 P4 P5), so that each pose is
    approached from both sides and the lost motion of the drives shows in RP."""
    out: list[str] = []
    for c in range(cycles):
        out += list(CYCLE) if (c % 2 == 0 or not alternate) else [CYCLE[0], *CYCLE[:0:-1]]
    return out


def pose_test_poses(guard: Guard, cycles: int, alternate: bool = False, rotation: FloatArray | None = None
                    ) -> tuple[IsoTestCube, CampaignPoses]:
    """The test cube and the cycles' poses in visiting order (5 x cycles), at the work orientation (or
    `rotation` (3, 3): `tilted_work_orientation`'s)."""
    if not (isinstance(cycles, int) and 1 <= cycles <= 1000):
        raise RequestError(f"pose_test_cycles must be an integer in [1, 1000], got {cycles!r}")
    cube = iso_test_cube(guard, rotation=rotation)
    names = cycle_order(cycles, alternate)
    order = [POSES.index(n) for n in names]
    labels = [f"{n} cycle {k // 5 + 1}" for k, n in enumerate(names)]
    rot = np.repeat(cube.rotation[None], len(order), axis=0)
    return cube, CampaignPoses(cube.positions[order].copy(), rot, labels)


@dataclass(frozen=True)
class DirectionalPlan:
    """The vAP part of the pose test (§7.3): per measured pose (N) the pose and the approach position it is
    reached from (N, 3), m (a straight move along +x, +y or +z of the base frame)."""

    poses: CampaignPoses
    approach: FloatArray  # (N, 3) m

    def with_approaches(self) -> CampaignPoses:
        """The approach poses interleaved before their poses, labelled '<pose's label> approach' (for a
        simulation that measures every pose it visits; the analysis leaves them out)."""
        n = len(self.poses.labels)
        pos = np.empty((2 * n, 3))
        pos[0::2], pos[1::2] = self.approach, self.poses.positions
        rot = np.repeat(self.poses.rotations, 2, axis=0)
        labels = [lab for lb in self.poses.labels for lab in (f"{lb} approach", lb)]
        return CampaignPoses(pos, rot, labels)


def lead_in(cube: IsoTestCube) -> CampaignPoses:
    """The one pose the test starts from (LEAD_IN): P2 at the test orientation."""
    return CampaignPoses(cube.positions[[POSES.index("P2")]].copy(), cube.rotation[None].copy(), [LEAD_IN])


def directional_poses(guard: Guard, cube: IsoTestCube, cycles: int, approach_distance: float = APPROACH_DISTANCE
                      ) -> DirectionalPlan:
    """Each of VAP_POSES approached `cycles` times from each of the three directions (cycle by cycle: P1
    from x, y, z, then P2 ...), the approach `approach_distance` (m) before the pose; RequestError for bad
    numbers, CalibrationError when the guard refuses an approach pose."""
    if not (isinstance(cycles, int) and 0 <= cycles <= 100):
        raise RequestError(f"pose_test_direction_cycles must be an integer in [0, 100], got {cycles!r}")
    if not (math.isfinite(approach_distance) and 0.001 <= approach_distance <= 0.2):
        raise RequestError(f"pose_test_approach_distance must be in [0.001, 0.2] m, got {approach_distance}")
    pos: list[FloatArray] = []
    app: list[FloatArray] = []
    labels: list[str] = []
    for c in range(1, cycles + 1):
        for name in VAP_POSES:
            for j, axis in enumerate(DIRECTIONS):
                p = cube.positions[POSES.index(name)]
                pos.append(p)
                app.append(p - approach_distance * np.eye(3)[j])
                labels.append(f"{name} from {axis} cycle {c}")
    n = len(labels)
    if n:
        a = np.array(app)
        res = guard.check(a, np.repeat(cube.rotation[None], n, axis=0))
        bad = np.flatnonzero(~res.ok)
        if bad.size:
            raise CalibrationError(f"the guard refuses the approach pose of {labels[bad[0]]} at "
                                   f"{np.round(a[bad[0]] * 1e3, 2).tolist()} mm: {'; '.join(res.reasons(int(bad[0])))}")
    rot = np.repeat(cube.rotation[None], n, axis=0)
    return DirectionalPlan(CampaignPoses(np.array(pos).reshape(-1, 3), rot, labels), np.array(app).reshape(-1, 3))


@dataclass
class PoseTestResult:
    """Per test pose: its commanded position, the attained positions and rotations in time order, and
    the characteristics (None for a pose with fewer than 2 complete measurements)."""

    commanded: dict[str, FloatArray]  # name -> (3,) m
    attained: dict[str, FloatArray]  # name -> (n, 3) m
    rotations: dict[str, FloatArray]  # name -> (n, 3, 3)
    characteristics: dict[str, PoseCharacteristics | None]
    cycles_complete: int
    warnings: list[str]
    #: AD and RD (§7.4) between DISTANCE_POSES, cycle by cycle (None: fewer than 2 cycles with both)
    distance: DistanceCharacteristics | None = None
    distance_pairs: int = 0
    #: vAP (§7.3) per pose, m (None: not every direction measured), vAP_a, b, c (3,) rad, and how many
    #: approaches each direction had (pose -> {x, y, z} -> count)
    vap: dict[str, float | None] = field(default_factory=dict)
    vap_abc: dict[str, FloatArray | None] = field(default_factory=dict)
    direction_counts: dict[str, dict[str, int]] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"cycles_complete": self.cycles_complete, "warnings": self.warnings, "poses": {}}
        for name in POSES:
            ch = self.characteristics.get(name)
            row: dict[str, Any] = {"measurements": len(self.attained.get(name, ()))}
            if name in self.commanded:
                row["commanded_mm"] = (self.commanded[name] * 1e3).tolist()
            if ch is not None:
                row.update(ap_mm=ch.ap_p * 1e3, ap_xyz_mm=(ch.ap_xyz * 1e3).tolist(), rp_mm=ch.rp_l * 1e3,
                           l_mean_mm=ch.l_mean * 1e3, l_sd_mm=ch.l_sd * 1e3,
                           barycentre_mm=(ch.barycentre * 1e3).tolist())
                if ch.ap_abc is not None and ch.rp_abc is not None:
                    row.update(ap_abc_deg=np.degrees(ch.ap_abc).tolist(), rp_abc_deg=np.degrees(ch.rp_abc).tolist())
            if self.direction_counts.get(name):
                row["vap_approaches"] = dict(self.direction_counts[name])
            vap, vabc = self.vap.get(name), self.vap_abc.get(name)
            if vap is not None:
                row["vap_mm"] = vap * 1e3
                if vabc is not None:
                    row["vap_abc_deg"] = np.degrees(vabc).tolist()
            out["poses"][name] = row
        vaps = [v for v in self.vap.values() if v is not None]
        out["vap_max_mm"] = max(vaps) * 1e3 if vaps else None
        out["orientation_angles"] = "a, b, c: rotations about the base frame's x, y, z (R = Rz(c) Ry(b) Rx(a))"
        chars = [c for c in self.characteristics.values() if c is not None]
        out["ap_max_mm"] = max(c.ap_p for c in chars) * 1e3 if chars else None
        out["rp_max_mm"] = max(c.rp_l for c in chars) * 1e3 if chars else None
        d = self.distance
        out["distance"] = None if d is None else {
            "between": list(DISTANCE_POSES), "cycles": self.distance_pairs, "ad_mm": d.ad_p * 1e3,
            "ad_xyz_mm": (d.ad_xyz * 1e3).tolist(), "rd_mm": d.rd_p * 1e3, "rd_xyz_mm": (d.rd_xyz * 1e3).tolist()}
        return out


class ContinuousSamples:
    """The tracker's continuous-mode samples of the model's reflectors in time order, cut into the windows
    the events bracket (a path's traversal, a pose's approach)."""

    def __init__(self, data: CampaignData, model: CalibratedModel) -> None:
        self.model = model
        self.names = tuple(REFLECTORS[: len(model.reflectors)])
        self.samples = sorted((p for p in data.continuous if p.name in self.names), key=lambda p: p.stamp)
        self.stamps = np.array([p.stamp for p in self.samples])

    def __bool__(self) -> bool:
        return bool(self.samples)

    def poses(self, t0: float, t1: float, rot_cmd: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray | None, str]:
        """`continuous_poses` of the samples stamped in [t0, t1] s."""
        lo, hi = np.searchsorted(self.stamps, t0, "left"), np.searchsorted(self.stamps, t1, "right")
        return continuous_poses(self.samples[lo:hi], self.names, self.model.reflectors, self.model, rot_cmd)


def continuous_poses(recs: list[PointRecord], names: tuple[str, ...], refl: FloatArray, model: CalibratedModel,
                     rot_cmd: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray | None, str]:
    """(times (M,), TCP positions (M, 3) in the model's base frame, platform rotations (M, 3, 3) or None,
    what was measured) from the tracker's continuous samples: the fitted platform pose where every sample
    has the three reflectors (a 6-DoF target), else the first reflector shifted back by its commanded
    offset from the TCP (no rotations)."""
    by_stamp: dict[float, dict[str, FloatArray]] = {}
    for r in recs:
        by_stamp.setdefault(round(r.stamp, 6), {})[r.name] = r.point
    t = np.array(sorted(by_stamp))
    if len(t) == 0:
        return t, np.zeros((0, 3)), None, ""
    full = [s for s in t if len(by_stamp[s]) == len(names)]
    if len(refl) >= 3 and len(full) >= 0.9 * len(t):  # a 6-DoF target: the platform pose at each sample
        tt = np.array(full)
        meas = np.array([[model.base_frame.apply(by_stamp[s][n][None])[0] for n in names] for s in full])
        rot, tr = fit_rigid_batch(refl, meas)
        return tt, tr, rot, "TCP (6-DoF target: the three reflectors at once)"
    first = names[0]
    tt = np.array([s for s in t if first in by_stamp[s]])
    pts = np.array([model.base_frame.apply(by_stamp[s][first][None])[0] for s in tt])
    return tt, pts - rot_cmd @ refl[0], None, f"{first} (shifted by its commanded offset from the TCP)"


#: m, the limit band of the stabilisation time: above the continuous single shots' noise (about 0.03 mm
#: RMS at the TCP, 0.065 mm at most over a second of samples, with the simulated tracker)
STABILISATION_BAND = 0.1e-3


def stabilisation_characteristics(data: CampaignData, model: CalibratedModel, band: float = STABILISATION_BAND,
                                  step: str = STEP) -> dict[str, Any]:
    """Pose stabilisation time and overshoot (ISO 9283 §7.5 and §7.6) of every pose-test approach the tracker
    followed in continuous mode (events approach_started .. pose_reached .. measured), per test pose:
    the stabilisation times (first entry into the limit band of radius `band` around the attained
    pose, the mean of the last samples, until it stays), the time from the 'attained pose' signal (the
    planner's end of motion) until it stays, and the overshoot (after the first entry, the largest
    excursion past the attained pose along the direction of entry). Empty when the test ran without
    continuous tracking."""
    if not (np.isfinite(band) and band > 0):
        raise RequestError(f"the stabilisation band must be > 0 m, got {band}")
    samples = ContinuousSamples(data, model)
    if not samples:
        return {}
    per: dict[str, dict[str, list[float]]] = {}
    start: dict[str, Any] = {}
    signal: dict[str, float] = {}
    measured = ""
    for ev in data.events:
        if ev.step != step:
            continue
        if ev.event == "approach_started":
            start[ev.label] = ev
        elif ev.event == "pose_reached" and ev.label in start:
            signal[ev.label] = ev.stamp
        elif ev.event == "measured" and ev.label.split(":")[0] in start:
            label = ev.label.split(":")[0]
            st = start.pop(label)
            t_sig = signal.pop(label, None)
            m = LABEL.match(label)
            if m is None or t_sig is None:
                continue
            t, pos, _rot, what = samples.poses(st.stamp, ev.stamp, st.commanded_rotation)
            if len(t) < 12:
                continue
            measured = measured or what
            s = stabilisation(t, pos, band)
            row = per.setdefault(m.group(1), {"time_s": [], "after_signal_s": [], "overshoot_mm": []})
            row["overshoot_mm"].append(s.overshoot * 1e3)
            row["time_s"].append(s.time)
            if np.isfinite(s.time):
                first = float(t[int(np.argmax(np.linalg.norm(pos - s.attained, axis=1) <= band))])
                row["after_signal_s"].append(max(0.0, first + s.time - t_sig))
            else:
                row["after_signal_s"].append(float("nan"))
    out: dict[str, Any] = {"band_mm": band * 1e3, "measured_point": measured, "poses": {}}
    for name in POSES:
        if name not in per:
            continue
        times = np.array(per[name]["time_s"])
        after = np.array(per[name]["after_signal_s"])
        over = np.array(per[name]["overshoot_mm"])
        ok = np.isfinite(times)
        out["poses"][name] = {
            "approaches": len(times), "never_settled": int((~ok).sum()),
            "stabilisation_s_mean": float(times[ok].mean()) if ok.any() else None,
            "stabilisation_s_max": float(times[ok].max()) if ok.any() else None,
            "after_signal_s_max": float(np.nanmax(after)) if np.isfinite(after).any() else None,
            "overshoot_mm_max": float(np.nanmax(over)) if np.isfinite(over).any() else None}
    return out


def attained_poses(data: CampaignData, model: CalibratedModel, step: str = STEP
                   ) -> tuple[list[str], FloatArray, FloatArray, FloatArray, FloatArray]:
    """(labels, commanded positions (N, 3) and rotations (N, 3, 3), attained positions (N, 3) and
    rotations (N, 3, 3)) at the step's poses with every reflector measured, in the model's frames, in
    time order."""
    refl = model.reflectors
    if len(refl) < 3:
        raise CalibrationError("the model has no reflector coordinates (metrology.reflectors_mm): it cannot "
                               "measure platform poses")
    use = [p for p in data.of_step(step) if p.has(REFLECTORS[: len(refl)])]
    if not use:
        raise CalibrationError(f"no pose of step '{step}' has the platform reflectors measured")
    meas = np.array([[model.base_frame.apply(p.points[n]) for n in REFLECTORS[: len(refl)]] for p in use])
    rot, tr = fit_rigid_batch(refl, meas)
    return ([p.label for p in use], np.array([p.commanded_position for p in use]),
            np.array([p.commanded_rotation for p in use]), tr, rot)


def pose_test_characteristics(data: CampaignData, model: CalibratedModel, step: str = STEP) -> PoseTestResult:
    labels, cmd, cmd_rot, pos, rot = attained_poses(data, model, step)
    commanded: dict[str, FloatArray] = {}
    commanded_rot: dict[str, FloatArray] = {}
    idx: dict[str, list[int]] = {n: [] for n in POSES}
    cycles: dict[str, set[int]] = {n: set() for n in POSES}
    by_cycle: dict[str, dict[int, int]] = {n: {} for n in POSES}  # pose -> cycle -> index
    warnings: list[str] = []
    directional: dict[str, dict[str, list[int]]] = {n: {d: [] for d in DIRECTIONS} for n in POSES}
    for k, lab in enumerate(labels):
        m = LABEL.match(lab)
        if m is None:
            md = DIRECTION_LABEL.match(lab)
            if md is not None:
                directional[md.group(1)][md.group(2)].append(k)
                continue
            if lab == LEAD_IN or (lab.endswith(" approach") and DIRECTION_LABEL.match(lab[: -len(" approach")])):
                continue  # where the test or a vAP approach starts: moved to, not a test pose
            warnings.append(f"pose '{lab}' of step {step} is not a test pose: left out")
            continue
        name = m.group(1)
        if name in commanded and np.abs(commanded[name] - cmd[k]).max() > 1e-9:
            raise CalibrationError(f"{name} was commanded at two positions in one test ({commanded[name]} and {cmd[k]}"
                                   " m): one bag per test")
        commanded[name], commanded_rot[name] = cmd[k], cmd_rot[k]
        idx[name].append(k)
        cycles[name].add(int(m.group(2)))
        by_cycle[name][int(m.group(2))] = k
    complete = len(set.intersection(*cycles.values())) if all(cycles.values()) else 0
    attained = {n: pos[i] for n, i in idx.items() if i}
    rotations = {n: rot[i] for n, i in idx.items() if i}
    chars: dict[str, PoseCharacteristics | None] = {}
    for n in POSES:
        if len(idx[n]) >= 2:
            chars[n] = pose_characteristics(commanded[n], attained[n], commanded_rot[n], rotations[n])
        else:
            chars[n] = None
            warnings.append(f"{n}: {len(idx[n])} measurement(s), at least 2 are needed for its characteristics")
    first, second = DISTANCE_POSES
    pairs = sorted(set(by_cycle[first]) & set(by_cycle[second]))
    distance = None
    if len(pairs) >= 2:
        distance = distance_characteristics(commanded[first], commanded[second],
                                            pos[[by_cycle[first][c] for c in pairs]],
                                            pos[[by_cycle[second][c] for c in pairs]])
    vap: dict[str, float | None] = {}
    vap_abc: dict[str, FloatArray | None] = {}
    counts: dict[str, dict[str, int]] = {}
    for n in POSES:
        by_dir = directional[n]
        counts[n] = {d: len(i) for d, i in by_dir.items() if i}
        if not counts[n]:
            continue
        if not all(by_dir.values()):
            vap[n] = vap_abc[n] = None
            warnings.append(f"{n}: vAP needs every direction measured, got {counts[n]}")
            continue
        bary = np.array([pos[by_dir[d]].mean(axis=0) for d in DIRECTIONS])
        c_rot = cmd_rot[by_dir[DIRECTIONS[0]][0]]
        mean_abc = np.array([abc_deviation(c_rot, rot[by_dir[d]]).mean(axis=0) for d in DIRECTIONS])
        vap[n], vap_abc[n] = multidirectional_variation(bary, mean_abc)
    return PoseTestResult(commanded, attained, rotations, chars, complete, warnings, distance, len(pairs),
                          vap, vap_abc, counts)
