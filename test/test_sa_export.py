"""The export formats a metrology user has: SpatialAnalyzer's ASCII point export and the project's point list, with the
target map; the cell's target layout file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.metrology.pointfile import parse_points
from hexapod_ros.core.metrology.target_map import load_target_map, parse_target_map
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, TargetLayout, load_layout

ROOT = Path(__file__).resolve().parent.parent

SA_EXPORT = """// SpatialAnalyzer 2023.1 ASCII export
// Working frame: Tracker
A HEXAPOD leg_1_ball 1012.3310 127.0040 310.5520
A,HEXAPOD,leg_2_ball,-400.5,900.25,305.0
HEXAPOD nest_1 1250.0 0.0 20.0 0.010
A HEXAPOD rod_3_ball 5.0 6.0 7.0 0.008 0.009 0.012 2026/12/25 10:01:02.5
A HEXAPOD platform_reflector_1 550 0 1226.9 12/25/2026 10:01:03
A HEXAPOD platform_reflector_2 -275 476 1226.9 2026-12-25T10:01:04
"""


def test_an_sa_export_gives_each_point_its_name_coordinates_uncertainty_and_time() -> None:
    res = parse_points(SA_EXPORT, "export.txt")
    assert res.errors == []
    by = {r.name: r for r in res.records}
    assert list(by) == ["leg_1_ball", "leg_2_ball", "nest_1", "rod_3_ball", "platform_reflector_1",
                        "platform_reflector_2"]
    assert np.allclose(by["leg_1_ball"].position, [1.012331, 0.127004, 0.310552], atol=1e-12)
    assert np.allclose(by["leg_2_ball"].position, [-0.4005, 0.90025, 0.305])
    assert by["leg_1_ball"].sigma is None and by["leg_1_ball"].time is None
    assert by["nest_1"].sigma.shape == (3,) and np.allclose(by["nest_1"].sigma, [10e-6] * 3)  # one: each axis
    assert np.allclose(by["rod_3_ball"].sigma, [8e-6, 9e-6, 12e-6])
    t0 = by["rod_3_ball"].time
    assert t0 is not None and abs(t0 - 1798192862.5) < 1e-6  # 2026-12-25 10:01:02.5 UTC
    assert by["platform_reflector_1"].time == pytest.approx(t0 + 0.5)
    assert by["platform_reflector_2"].time == pytest.approx(t0 + 1.5)


def test_an_sa_export_in_metres_and_the_target_map_rename_points() -> None:
    tm = parse_target_map("leg_1_ball A;HEXAPOD;LB1\nnest_1 A;NESTS;N1\n")
    res = parse_points("# units: m\nA HEXAPOD LB1 1.0 2.0 3.0\nA NESTS N1 4 5 6\nA OTHER N1 7 8 9\n", target_map=tm)
    names = [r.name for r in res.records]
    assert names == ["leg_1_ball", "nest_1", "N1"] and np.allclose(res.records[1].position, [4, 5, 6])
    # the map applies to a point list too
    res = parse_points("LB1, 1, 2, 3\n", target_map=tm)
    assert res.records[0].name == "leg_1_ball" and np.allclose(res.records[0].position, [1e-3, 2e-3, 3e-3])


def test_bad_sa_rows_are_named_and_the_good_ones_kept() -> None:
    text = ("A HEXAPOD a 1 2 3\n"
            "A HEXAPOD b 1 2\n"            # too few coordinates
            "A HEXAPOD c 1 2 3 0.1 0.2\n"  # two uncertainty columns
            "A HEXAPOD d 1 2 3 2026/13/45 10:00:00\n"  # no such date
            "A HEXAPOD e 1 2 3 -0.1\n"     # a negative uncertainty
            "A HEXAPOD f 1 2 inf\n"
            "A HEXAPOD a 4 5 6\n"          # the same target twice
            "W X Y Z a 1 2 3\n")           # too many name fields
    res = parse_points(text, "s.txt")
    assert [r.name for r in res.records] == ["a"]
    assert len(res.errors) == 7
    for line, what in ((2, "name fields"), (3, "uncertainty columns"), (4, "time stamp"), (5, ">= 0"), (6, "finite"),
                       (7, "duplicate"), (8, "name fields")):
        assert any(f"line {line}" in e and what in e for e in res.errors), (line, what, res.errors)


def test_the_project_point_list_still_reads_as_before() -> None:
    res = parse_points("name, x, y, z, sx, sy, sz, time\np1, 1, 2, 3, 0.01, 0.01, 0.02, 12.5\np2 4 5 6\n")
    assert [r.name for r in res.records] == ["p1", "p2"] and res.records[0].time == 12.5
    assert np.allclose(res.records[0].sigma, [1e-5, 1e-5, 2e-5])


def test_the_shipped_layout_file_is_the_built_in_layout_and_round_trips(tmp_path: Path) -> None:
    lay = load_layout(ROOT / "config" / "targets.yaml")
    assert np.array_equal(lay.nests, DEFAULT_LAYOUT.nests) and np.array_equal(lay.reflectors, DEFAULT_LAYOUT.reflectors)
    assert (lay.lower_offset, lay.upper_offset) == (DEFAULT_LAYOUT.lower_offset, DEFAULT_LAYOUT.upper_offset)
    back = TargetLayout.from_dict(lay.to_dict())
    assert np.array_equal(back.nests, lay.nests) and back.upper_offset == lay.upper_offset
    assert load_layout("") is DEFAULT_LAYOUT
    f = tmp_path / "cell.yaml"
    f.write_text("nests: [[1, 0, 0], [0, 1, 0], [-1, -1, 0], [0.5, 0.5, 0.1]]\nleg_ball_offset: 0.25\n")
    own = load_layout(f)
    assert own.nests.shape == (4, 3) and own.lower_offset == 0.25 and own.names()[3] == "nest_4"


@pytest.mark.parametrize("text, what", [
    ("nests: [[0, 0, 0], [1, 0, 0]]\n", "at least 3"),
    ("nests: [[0, 0, 0], [1, 0, 0], [2, 0, 0]]\n", "collinear"),
    ("reflectors: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]\n", "collinear"),
    ("leg_ball_offset: -1\n", "leg_ball_offset"),
    ("rod_ball_offset: .nan\n", "rod_ball_offset"),
    ("nests: [[0, 0, x], [1, 0, 0], [0, 1, 0]]\n", "nests"),
    ("nest: []\n", "unknown keys"),
    ("- 1\n", "mapping"),
])
def test_a_bad_layout_file_is_refused_naming_the_field(tmp_path: Path, text: str, what: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigurationError, match=what):
        load_layout(f)


def test_a_target_map_file(tmp_path: Path) -> None:
    f = tmp_path / "map.txt"
    f.write_text("// SA names of the nests\nnest_1 NESTS;N1\n")
    m = load_target_map(f, "B", "G")
    assert m.sa_point("nest_1").text() == "B;NESTS;N1" and m.sa_point("leg_1_ball").text() == "B;G;leg_1_ball"
    with pytest.raises(ConfigurationError, match="target map"):
        load_target_map(tmp_path / "missing.txt")


def test_calibrate_leaves_a_drift_flagged_step_out_unless_accepted(capsys: pytest.CaptureFixture[str]) -> None:
    from hexapod_ros.cli.calibrate import drift_screened
    from hexapod_ros.core.calibration.data import CampaignData, EventRecord, PointRecord, assemble_campaign

    z3, eye = np.zeros(3), np.eye(3)

    def ev(t: float, step: str, event: str, k: int = 0, label: str = "") -> EventRecord:
        return EventRecord(t, step, event, k, label, z3, eye, np.zeros(6))

    drift_ok = '{"step": "base_joints", "drift": {"max_mm": 0.02, "tolerance_mm": 0.1, "flagged": false}}'
    drift_bad = '{"step": "platform_joints", "drift": {"max_mm": 0.31, "tolerance_mm": 0.1, "flagged": true}}'
    events = [ev(0, "register_station", "completed", label='{"layout": {"leg_ball_offset": 0.25}}'),
              ev(1, "base_joints", "pose_reached", 1), ev(2, "base_joints", "measured", 1),
              ev(3, "base_joints", "completed", label=drift_ok),
              ev(4, "platform_joints", "pose_reached", 1), ev(5, "platform_joints", "measured", 1),
              ev(6, "platform_joints", "pose_reached", 2), ev(7, "platform_joints", "measured", 2),
              ev(8, "platform_joints", "completed", label=drift_bad)]
    points = [PointRecord(t, "leg_1_ball", np.ones(3), eye * 1e-10) for t in (1.5, 4.5, 6.5)]
    data: CampaignData = assemble_campaign(events, points)
    assert data.layout == {"leg_ball_offset": 0.25} and data.drift_flagged() == ["platform_joints"]
    left = drift_screened(data, accept=False, quiet=False)
    assert [p.step for p in left.poses] == ["base_joints"] and "left out 2 poses of platform_joints" in left.warnings[-1]
    err = capsys.readouterr().err
    assert "platform_joints (nests moved 0.31 mm, tolerance 0.1 mm)" in err and "--accept-drift" in err
    kept = drift_screened(data, accept=True, quiet=False)
    assert len(kept.poses) == 3 and "used all the same" in capsys.readouterr().err
