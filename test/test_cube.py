"""The ISO 9283 test cube: the largest axis-aligned cube the workspace holds, checked by independent IK."""

from __future__ import annotations

import numpy as np
import pytest

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.workspace.cube import cube_inside_at, inscribed_cube


def _cube_points(centre: np.ndarray, side: float, n: int = 9) -> np.ndarray:
    """The cube's surface on an n x n grid per face, and its vertices."""
    u = np.linspace(-1, 1, n)
    a, b = (x.ravel() for x in np.meshgrid(u, u, indexing="ij"))
    faces = []
    for axis in range(3):
        for sgn in (-1.0, 1.0):
            f = np.zeros((a.size, 3))
            f[:, axis] = sgn
            f[:, (axis + 1) % 3], f[:, (axis + 2) % 3] = a, b
            faces.append(f)
    return centre + side / 2 * np.vstack(faces)


def _stroke_ok(kin: Kinematics, pts: np.ndarray, rotations: np.ndarray) -> bool:
    """Plain IK over every point x orientation: every leg within its stroke."""
    g = kin.geometry
    for r in rotations:
        legs = np.linalg.norm(pts[:, None, :] + (g.platform_joints @ r.T)[None] - g.base_joints[None], axis=2)
        if np.any(legs > g.stroke_max) or np.any(legs < g.stroke_min):
            return False
    return True


def test_the_level_cube_is_inside_and_one_percent_more_is_not(kin: Kinematics) -> None:
    cube = inscribed_cube(kin.geometry, 0.0, kin.home_position)
    assert cube.side > 0.2 and cube.side <= cube.side_upper <= cube.side + 3e-4
    eye = np.eye(3)[None]
    assert _stroke_ok(kin, _cube_points(cube.centre, cube.side, 21), eye)
    assert not _stroke_ok(kin, _cube_points(cube.centre, cube.side * 1.01, 41), eye)
    # the exact test agrees with the sampled oracle on either side of the side found
    assert cube_inside_at(kin.geometry, eye, cube.centre, cube.side)
    assert not cube_inside_at(kin.geometry, eye, cube.centre, cube.side_upper + 1e-6)


def test_the_tilted_cube_holds_every_sampled_orientation_of_the_cone(kin: Kinematics) -> None:
    tilt = np.radians(5.0)
    level = inscribed_cube(kin.geometry, 0.0, kin.home_position)
    cube = inscribed_cube(kin.geometry, tilt, level.centre)
    assert 0.05 < cube.side < level.side and cube.side <= cube.side_upper
    rng = np.random.default_rng(3)
    phi = rng.uniform(-np.pi, np.pi, 60)
    theta = np.concatenate([np.full(30, tilt), rng.uniform(0, tilt, 30)])
    rots = tt_to_matrix(phi, theta, np.zeros(60)).reshape(-1, 3, 3)  # zero torsion, as the cone
    assert _stroke_ok(kin, _cube_points(cube.centre, cube.side, 9), rots)
    # the certificate is close to what sampling allows: within 2 % of the side
    assert cube.side_upper - cube.side < 0.02 * cube.side, (cube.side, cube.side_upper)


def test_no_cube_where_there_is_no_workspace(nominal: HexapodGeometry) -> None:
    with pytest.raises(WorkspaceError, match="no cube"):
        inscribed_cube(nominal, 0.0, np.array([0.0, 0.0, 3.0]))
    with pytest.raises(WorkspaceError, match="tilt_max"):
        inscribed_cube(nominal, np.radians(95.0), np.array([0.0, 0.0, 1.2]))
