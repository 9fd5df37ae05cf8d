"""Issue 28 §4: the guard's segment and setpoint check, in core (core.motion.guard_stage), tested without DDS.

Oracles: leg lengths by a plain loop over |p + R b_i - a_i|; leg rates by central differences of those
lengths along the segment's own motion; the single-pose (compiled) check against the segment's (numpy) one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel, save_calibrated
from hexapod_ros.core.model.cell_model import CellModel, load_cell_model
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.orientation import matrix_to_quaternion, rotation_vector_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.motion.guard_stage import GuardStage
from hexapod_ros.core.violation_bits import VIOLATION_INVALID
from hexapod_ros.resources import default_geometry_file

OFFSET = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.5]) * 1e-3
GAIN = np.array([1e-3, -2e-3, 0.0, 5e-4, 0.0, -1e-3])


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> CellModel:
    path = Path(tmp_path_factory.mktemp("stage")) / "model.yaml"
    save_calibrated(CalibratedModel(load_geometry(default_geometry_file()), ActuatorCorrection(OFFSET, GAIN),
                                    Rigid.identity(), np.zeros((0, 3)), {"method": "test"}), path)
    return load_cell_model(path)


@pytest.fixture(scope="module")
def stage(calibrated: CellModel) -> GuardStage:
    return GuardStage(calibrated, Guard(calibrated.kin))


def _motion(model: CellModel, t: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, 3), (N, 3, 3) of a constant twist [v; w] from home (w about the base frame's axes)."""
    p0, r0 = model.kin.home_position, model.kin.home_rotation
    p = p0 + t[:, None] * v
    r = np.stack([rotation_vector_to_matrix(w * tk) @ r0 for tk in t])
    return p, r


def _plain_lengths(model: CellModel, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    g = model.kin.geometry
    out = np.empty((len(p), 6))
    for k in range(len(p)):
        for i in range(6):
            out[k, i] = np.linalg.norm(p[k] + r[k] @ g.platform_joints[i] - g.base_joints[i])
    return out


def test_a_segment_inside_is_converted_to_actuator_commands_and_rates(stage: GuardStage, calibrated: CellModel) -> None:
    t = np.linspace(0.0, 0.5, 26)
    v, w = np.array([0.02, -0.01, 0.015]), np.array([0.02, 0.01, -0.03])
    p, r = _motion(calibrated, t, v, w)
    tw = np.tile(np.concatenate([v, w]), (t.size, 1))
    out = stage.segment("probe", t, p, matrix_to_quaternion(r), tw)
    assert out.ok, out.reason
    real = _plain_lengths(calibrated, p, r)
    assert np.allclose(out.commands, (real - OFFSET) / (1 + GAIN), atol=1e-9)  # the calibration's own law
    h = 1e-5
    rate = np.empty_like(real)
    for k, tk in enumerate(t):
        pa, ra = _motion(calibrated, np.array([tk + h, tk - h]), v, w)
        la = _plain_lengths(calibrated, pa, ra)
        rate[k] = (la[0] - la[1]) / (2 * h) / (1 + GAIN)
    assert np.allclose(out.command_rates, rate, atol=1e-8), np.max(np.abs(out.command_rates - rate))


def test_the_whole_segment_is_refused_at_its_first_bad_sample(stage: GuardStage, calibrated: CellModel) -> None:
    t = np.linspace(0.0, 0.9, 10)
    p, r = _motion(calibrated, t, np.zeros(3), np.zeros(3))
    p = p.copy()
    p[6:, 2] += 2.0  # 2 m above home: far beyond every leg's stroke, from sample 6 on
    out = stage.segment("trajectory 7 segment 3", t, p, matrix_to_quaternion(r), np.zeros((10, 6)))
    assert not out.ok and out.bad_sample == 6 and out.violations
    assert out.commands.shape == (0, 6)  # nothing of a refused segment is converted
    assert "trajectory 7 segment 3: sample 6 at t = 0.600 s" in out.reason
    assert out.bad_pose is not None and np.allclose(out.bad_pose[0], p[6])


@pytest.mark.parametrize(("change", "words"), [
    ("times", "finite and increasing"), ("count", "as many time_from_start"), ("norm", "not a unit quaternion"),
    ("nan", "must be finite"), ("empty", "as many time_from_start"),
])
def test_a_malformed_segment_is_refused_as_invalid_naming_the_problem(stage: GuardStage, calibrated: CellModel,
                                                                      change: str, words: str) -> None:
    t = np.linspace(0.0, 0.4, 5)
    p, r = _motion(calibrated, t, np.zeros(3), np.zeros(3))
    q, tw = matrix_to_quaternion(r), np.zeros((5, 6))
    if change == "times":
        t = t[[0, 1, 1, 3, 4]]
    elif change == "count":
        tw = tw[:4]
    elif change == "norm":
        q = q * np.array([[1.0], [1.0], [1.01], [1.0], [1.0]])
    elif change == "nan":
        tw = tw.copy()
        tw[2, 4] = np.nan
    else:
        t, p, q, tw = t[:0], p[:0], q[:0], tw[:0]
    out = stage.segment("s", t, p, q, tw)
    assert not out.ok and out.violations == VIOLATION_INVALID and words in out.reason, out.reason


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-0.25, 0.25)] * 3, *[st.floats(-0.35, 0.35)] * 3), min_size=1, max_size=6))
def test_a_segment_passes_exactly_when_each_of_its_poses_passes_alone(stage: GuardStage, calibrated: CellModel,
                                                                      offsets: list[tuple[float, ...]]) -> None:
    """The segment's numpy check against the compiled single-pose check, pose by pose."""
    d = np.array(offsets)
    p = calibrated.kin.home_position + d[:, :3]
    r = np.stack([rotation_vector_to_matrix(x) @ calibrated.kin.home_rotation for x in d[:, 3:]])
    one = [stage.setpoint(p[k], r[k]) for k in range(len(p))]
    out = stage.segment("s", np.arange(len(p)) * 0.1, p, matrix_to_quaternion(r), np.zeros((len(p), 6)))
    assert out.ok == all(c.ok for c in one)
    if out.ok:
        assert np.allclose(out.commands, np.stack([c.command for c in one]), atol=1e-12)
    else:
        assert out.bad_sample == next(k for k, c in enumerate(one) if not c.ok)
        assert out.violations == one[out.bad_sample].violations
