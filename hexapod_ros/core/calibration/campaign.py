"""The calibration campaign's poses, computed from the workspace rather than hard-coded (paper §3).

  base joints      translations at one height in 8 horizontal directions, each to the furthest
                   pose the guard allows (less a margin), plus the centre: every leg's lower body
                   swings as far as the workspace lets it, in four directions and their diagonals
                   (the paper's poses at z = 307.9 mm are its instance of this)
  platform joints  rotations of the platform about its centre: tilts at 8 azimuths and torsions
                   both ways, each to the furthest pose allowed: the upper rods swing relative to
                   the platform
  actuators        all legs at 8 %, 50 % and 92 % of stroke (level poses)
  accuracy check   validation poses spread over the swept region (translations and tilts),
                   deterministic, not used for identification
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexapod_ros.core.calibration.data import ACCURACY_CHECK, ACTUATORS, BASE_JOINTS, DESIGNED_STEP, PLATFORM_JOINTS, POSE_TEST
from hexapod_ros.core.errors import CalibrationError, ConfigurationError
from hexapod_ros.core.metrology.targets import LEG_BALLS, REFLECTORS, ROD_BALLS
from hexapod_ros.core.model.orientation import matrix_to_rotation_vector, rotation_vector_to_matrix, tt_to_matrix
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.types import FloatArray

STROKE_LEVELS = (0.08, 0.50, 0.92)
#: what each step measures at its poses (the calibration node and the campaign simulation); the
#: reflectors everywhere give every pose its measured platform pose (the indirect method's data)
STEP_TARGETS = {BASE_JOINTS: LEG_BALLS + REFLECTORS, PLATFORM_JOINTS: ROD_BALLS + REFLECTORS,
                ACTUATORS: LEG_BALLS + ROD_BALLS + REFLECTORS, ACCURACY_CHECK: REFLECTORS,
                DESIGNED_STEP: REFLECTORS,  # a designed campaign's (core.calibration.design): the closure's data
                POSE_TEST: REFLECTORS}  # the ISO 9283 pose test (core.performance.pose_test)
#: tracker shots averaged per target where a step needs more than the calibration's 3: the pose test
#: measures repeatability, and ISO 9283 wants the measurement's uncertainty well below it (50 shots of the
#: simulated tracker: about 1.5 um at the TCP, against RP targets of 10 um)
STEP_REPEATS = {POSE_TEST: 50}


@dataclass(frozen=True)
class CampaignPoses:
    positions: FloatArray  # (N, 3) platform positions, base frame, m
    rotations: FloatArray  # (N, 3, 3)
    labels: list[str]


def scaled(poses: CampaignPoses, share: float) -> CampaignPoses:
    """The sweep scaled towards its centre pose (the first): translations and rotation vectors
    times `share` in (0, 1] (the calibration node's `sweep_share`)."""
    if not 0 < share <= 1:
        raise ConfigurationError(f"sweep_share must be in (0, 1], got {share}")
    if share == 1:
        return poses
    centre = poses.positions[0]
    rot = rotation_vector_to_matrix(share * matrix_to_rotation_vector(poses.rotations))
    return CampaignPoses(centre + share * (poses.positions - centre), rot, poses.labels)


def _furthest(guard: Guard, p0: FloatArray, r0: FloatArray, direction: FloatArray, reach: float, margin: float
              ) -> float:
    s, _, _ = guard.furthest_along(p0, r0, direction, reach)
    return max(0.0, s - margin)


def base_joint_poses(guard: Guard, z: float | None = None, margin: float = 0.005, reach: float = 0.5) -> CampaignPoses:
    kin = guard.kin
    p0 = kin.home_position.copy() if z is None else np.array([0.0, 0.0, z])
    r0 = np.eye(3)
    pos, rot, labels = [p0.copy()], [r0], ["centre"]
    for k in range(8):
        ang = k * np.pi / 4
        d = np.array([np.cos(ang), np.sin(ang), 0.0, 0.0, 0.0, 0.0])
        s = _furthest(guard, p0, r0, d, reach, margin)
        pos.append(p0 + s * d[:3])
        rot.append(r0)
        labels.append(f"translate {np.degrees(ang):.0f} deg, {s * 1e3:.1f} mm")
    return CampaignPoses(np.array(pos), np.array(rot), labels)


def platform_joint_poses(guard: Guard, margin_rad: float = 0.005, reach: float = 0.6) -> CampaignPoses:
    kin = guard.kin
    p0, r0 = kin.home_position.copy(), np.eye(3)
    pos, rot, labels = [p0.copy()], [r0], ["centre"]
    for k in range(8):
        az = k * np.pi / 4
        d = np.array([0.0, 0.0, 0.0, np.cos(az), np.sin(az), 0.0])
        s = _furthest(guard, p0, r0, d, reach, margin_rad)
        w = s * d[3:]
        pos.append(p0.copy())
        rot.append(rotation_vector_to_matrix(w))
        labels.append(f"tilt about {np.degrees(az):.0f} deg, {np.degrees(s):.2f} deg")
    for sign in (1.0, -1.0):
        d = np.array([0.0, 0.0, 0.0, 0.0, 0.0, sign])
        s = _furthest(guard, p0, r0, d, reach, margin_rad)
        pos.append(p0.copy())
        rot.append(tt_to_matrix(0.0, 0.0, sign * s).reshape(3, 3))
        labels.append(f"torsion {np.degrees(sign * s):+.2f} deg")
    return CampaignPoses(np.array(pos), np.array(rot), labels)


def actuator_poses(guard: Guard, levels: tuple[float, ...] = STROKE_LEVELS) -> CampaignPoses:
    kin = guard.kin
    g = kin.geometry
    pos: list[FloatArray] = []
    rot: list[FloatArray] = []
    labels: list[str] = []
    for f in levels:
        fk = kin.forward(g.stroke_min + f * (g.stroke_max - g.stroke_min))
        if not fk.success[0]:
            raise CalibrationError(f"no pose with every leg at {100 * f:.0f} % of stroke: {fk.message(0)}")
        pos.append(fk.position[0])
        rot.append(fk.rotation[0])
        labels.append(f"all legs at {100 * f:.0f} % of stroke")
    return CampaignPoses(np.array(pos), np.array(rot), labels)


def refused_poses(guard: Guard, poses: CampaignPoses, approach: FloatArray | None = None) -> list[str]:
    """'label: reasons' of every planned pose the guard refuses (and of every approach point (N, 3), taken at its
    pose's rotation), checked at once: a step checks its whole plan before its first motion."""
    out: list[str] = []
    if not poses.labels:
        return out
    res = guard.check_batch(poses.positions, poses.rotations)
    for k in np.flatnonzero(~res.ok):
        out.append(f"{poses.labels[k]}: {'; '.join(res.reasons(int(k)))}")
    if approach is not None:
        via = guard.check_batch(np.asarray(approach, dtype=np.float64), poses.rotations)
        for k in np.flatnonzero(~via.ok):
            out.append(f"approach to {poses.labels[k]}: {'; '.join(via.reasons(int(k)))}")
    return out


def workspace_poses(guard: Guard, n: int = 200, seed: int = 2036, reach: float = 0.6, tilt_deg: float = 30.0,
                    torsion_deg: float = 30.0) -> CampaignPoses:
    """n poses drawn uniformly over the whole workspace the guard passes: positions in a box of +-`reach` in x and y
    and +-reach/2 in z about home, orientations of tilt up to `tilt_deg` (any azimuth) and torsion within
    +-`torsion_deg`, each kept when the guard passes it (rejection sampling; the box and the angles enclose the
    5000E's reachable set under the guard's default limits: x and y within 0.46 m of home, z -0.22 to +0.20 m,
    tilt and torsion to 25 deg, so it is the guard that bounds the set)."""
    kin = guard.kin
    rng = np.random.default_rng(seed)
    pos: list[FloatArray] = []
    rot: list[FloatArray] = []
    for _ in range(400):
        m = 4 * n
        p = kin.home_position + rng.uniform(-1.0, 1.0, (m, 3)) * np.array([reach, reach, reach / 2])
        # tilt uniform over the spherical cap (cos uniform), azimuth and torsion uniform
        cos_t = rng.uniform(np.cos(np.radians(tilt_deg)), 1.0, m)
        rr = tt_to_matrix(rng.uniform(-np.pi, np.pi, m), np.arccos(cos_t),
                          np.radians(rng.uniform(-torsion_deg, torsion_deg, m))).reshape(m, 3, 3)
        ok = guard.check_batch(p, rr).ok
        pos.extend(p[ok])
        rot.extend(rr[ok])
        if len(pos) >= n:
            break
    if len(pos) < n:
        raise ConfigurationError(f"the guard passes too few poses of the workspace box to draw {n} (got {len(pos)})")
    return CampaignPoses(np.array(pos[:n]), np.array(rot[:n]), [f"workspace {k + 1}" for k in range(n)])


#: the columns of a pose file (the design region's, the user's own poses): mm and T&T degrees
POSE_FILE_COLUMNS = ("x_mm", "y_mm", "z_mm", "phi_deg", "theta_deg", "sigma_deg")


def read_pose_file(path: str | Path) -> CampaignPoses:
    """Poses from a CSV file: a header line naming POSE_FILE_COLUMNS (in any order; `#` lines are comments), then one
    pose per line, platform origin in the base frame (mm) and orientation in Tilt-and-Torsion angles (deg).
    ConfigurationError naming the file, the line and the field of what is wrong."""
    from hexapod_ros.core.config_file import read_bounded_text

    text = read_bounded_text(path, 10 << 20, "pose file", ConfigurationError)
    rows = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ConfigurationError(f"pose file '{path}': empty (a header {','.join(POSE_FILE_COLUMNS)}, then a pose a line)")
    header = [h.strip() for h in rows[0][1].split(",")]
    missing = [c for c in POSE_FILE_COLUMNS if c not in header]
    if missing:
        raise ConfigurationError(f"pose file '{path}' line {rows[0][0]}: header lacks {', '.join(missing)} (columns "
                                 f"{','.join(POSE_FILE_COLUMNS)}: mm and T&T degrees)")
    cols = [header.index(c) for c in POSE_FILE_COLUMNS]
    values = []
    for line_no, line in rows[1:]:
        fields = [f.strip() for f in line.split(",")]
        if len(fields) != len(header):
            raise ConfigurationError(f"pose file '{path}' line {line_no}: {len(fields)} fields, the header has "
                                     f"{len(header)}")
        try:
            v = [float(fields[c]) for c in cols]
        except ValueError:
            raise ConfigurationError(f"pose file '{path}' line {line_no}: not a number in {line.strip()!r}") from None
        bad = [POSE_FILE_COLUMNS[k] for k, x in enumerate(v) if not np.isfinite(x)]
        if bad:
            raise ConfigurationError(f"pose file '{path}' line {line_no}: {', '.join(bad)} not finite")
        values.append(v)
    if not values:
        raise ConfigurationError(f"pose file '{path}': a header and no pose")
    a = np.array(values)
    rot = tt_to_matrix(np.radians(a[:, 3]), np.radians(a[:, 4]), np.radians(a[:, 5])).reshape(-1, 3, 3)
    return CampaignPoses(a[:, :3] * 1e-3, rot, [f"{Path(path).name} pose {k + 1}" for k in range(len(values))])


def validation_poses(guard: Guard, n: int = 8, seed: int = 2010, share: float = 0.6) -> CampaignPoses:
    """n poses inside `share` of the swept translations and tilts, each checked by the guard."""
    kin = guard.kin
    rng = np.random.default_rng(seed)
    base = base_joint_poses(guard)
    radius = share * float(np.min(np.linalg.norm(base.positions[1:, :2] - base.positions[0, :2], axis=1)))
    pos: list[FloatArray] = []
    rot: list[FloatArray] = []
    labels: list[str] = []
    tries = 0
    while len(pos) < n and tries < 50 * n:
        tries += 1
        r = radius * np.sqrt(rng.random())
        a = rng.uniform(-np.pi, np.pi)
        p = kin.home_position + np.array([r * np.cos(a), r * np.sin(a), rng.uniform(-0.05, 0.05)])
        rr = tt_to_matrix(rng.uniform(-np.pi, np.pi), np.radians(rng.uniform(0.0, 4.0)), np.radians(rng.uniform(-3, 3)))
        if guard.check(p[None], rr).ok[0]:
            pos.append(p)
            rot.append(rr.reshape(3, 3))
            labels.append(f"validation {len(pos)}")
    return CampaignPoses(np.array(pos), np.array(rot), labels)
