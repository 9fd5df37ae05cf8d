"""Laser tracker model, station registration, point-file import."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.errors import PointFileError, RegistrationError
from hexapod_ros.core.metrology.pointfile import PointStream, parse_points
from hexapod_ros.core.metrology.tracker import TrackerErrorModel, measure, register_station
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid

NESTS_B = np.array([[1.2, 0.0, 0.02], [-0.6, 1.0, 0.02], [-0.6, -1.0, 0.02]])
NAMES = ["nest_1", "nest_2", "nest_3"]


def _station(seed: int) -> Rigid:
    rng = np.random.default_rng(seed)
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi), rng.uniform(0, 0.2), rng.uniform(-np.pi, np.pi)).reshape(3, 3)
    return Rigid(r, np.array([3.5, -1.0, 0.9]) + rng.uniform(-0.5, 0.5, 3))


def test_noise_is_anisotropic_with_the_mpe_sizes() -> None:
    model = TrackerErrorModel()
    station = Rigid(np.eye(3), np.zeros(3))
    target = np.array([[5.0, 0.0, 0.0]])  # 5 m along x
    rng = np.random.default_rng(0)
    pts = np.concatenate([measure(target, station, model, rng)[0] for _ in range(4000)])
    err = pts - target
    sr, stv = model.sigmas(np.array([5.0]))
    assert np.std(err[:, 0]) == pytest.approx(sr[0], rel=0.06)  # along the beam: (10 + 0.3*5)/2 um
    assert np.std(err[:, 1]) == pytest.approx(stv[0], rel=0.06)  # across: (15 + 6*5)/2 um
    assert np.std(err[:, 2]) == pytest.approx(stv[0], rel=0.06)
    assert stv[0] > 3 * sr[0]
    cov = model.covariance(target)[0]
    assert cov[0, 0] == pytest.approx(sr[0] ** 2) and cov[1, 1] == pytest.approx(stv[0] ** 2)


def test_lost_beam_gives_nan_not_a_wrong_point() -> None:
    model = TrackerErrorModel(lost_beam_probability=0.5)
    pts, _, lost = measure(np.tile(NESTS_B, (40, 1)), Rigid(np.eye(3), np.zeros(3)), model, np.random.default_rng(1))
    assert 20 < lost.sum() < 100
    assert np.all(np.isnan(pts[lost])) and np.all(np.isfinite(pts[~lost]))


@settings(max_examples=30)
@given(st.integers(0, 10_000))
def test_registration_recovers_the_station(seed: int) -> None:
    station = _station(seed)
    pts, _, _ = measure(NESTS_B, station, TrackerErrorModel(), np.random.default_rng(seed))
    reg = register_station(pts, NESTS_B, NAMES, tolerance=0.1e-3)
    assert np.allclose(reg.station.rotation, station.rotation, atol=2e-4)
    assert np.allclose(reg.station.translation, station.translation, atol=0.45e-3)  # worst of 430 seeds: 0.15 mm
    assert reg.rms < 0.05e-3


def test_a_disturbed_nest_is_caught_by_name() -> None:
    station = _station(3)
    moved = NESTS_B.copy()
    moved[1] += [0.0008, -0.0005, 0.0]  # nest_2 knocked by 0.9 mm since the base frame was defined
    pts, _, _ = measure(moved, station, TrackerErrorModel(), np.random.default_rng(2))
    with pytest.raises(RegistrationError, match="nest_2"):
        register_station(pts, NESTS_B, NAMES, tolerance=0.1e-3)
    pts[0] = np.nan
    with pytest.raises(RegistrationError, match="nest_1"):
        register_station(pts, NESTS_B, NAMES, tolerance=0.1e-3)
    with pytest.raises(RegistrationError, match="collinear"):
        line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
        register_station(line, line, NAMES, 1e-3)


GOOD = """# exported by metrology software
# units: mm
name, x, y, z, sx, sy, sz, time
leg1_ball_001, 1012.331, 127.004, 310.552, 0.008, 0.008, 0.012, 12.25
leg1_ball_002, 1013.100, 128.000, 311.000, 0.008, 0.008, 0.012, 12.75
"""


def test_point_file_good_rows_with_units_and_sigmas() -> None:
    res = parse_points(GOOD)
    assert not res.errors and res.unit == "mm" and len(res.records) == 2
    r = res.records[0]
    assert r.name == "leg1_ball_001" and np.allclose(r.position, [1.012331, 0.127004, 0.310552])
    assert r.sigma is not None and np.allclose(r.sigma, [8e-6, 8e-6, 12e-6]) and r.time == 12.25


def test_point_file_variants_delimiters_units_and_no_header() -> None:
    text = "// no header, whitespace separated, metres\n# units: m\nP1 1.0 2.0 3.0\nP2\t1.5\t2.5\t3.5\n"
    res = parse_points(text)
    assert [r.name for r in res.records] == ["P1", "P2"] and res.unit == "m" and not res.errors
    res = parse_points("Point;X[in];Y[in];Z[in]\nA;1;2;3\n")
    assert np.allclose(res.records[0].position, np.array([1, 2, 3]) * 0.0254)


def test_point_file_bad_rows_are_named_and_good_rows_kept() -> None:
    text = GOOD + "leg1_ball_003, 1014.0, nan, 312.0\nleg1_ball_004, 1015.0, 129.0\nleg1_ball_001, 1, 2, 3\n" \
                  "leg1_ball_005, 1016.0, abc, 313.0\nleg1_ball_006, 1017.0, 130.0, 314.0\n"
    res = parse_points(text, source="run.csv")
    assert [r.name for r in res.records] == ["leg1_ball_001", "leg1_ball_002", "leg1_ball_006"]
    assert len(res.errors) == 4
    joined = "\n".join(res.errors)
    assert "run.csv line 6" in joined and "not finite" in joined
    assert "need at least 4" in joined and "duplicate point name 'leg1_ball_001'" in joined and "'abc'" in joined


def test_point_file_fatal_problems() -> None:
    with pytest.raises(PointFileError, match="furlong"):
        parse_points("# units: furlong\nA 1 2 3\n")
    with pytest.raises(PointFileError, match="'z'"):
        parse_points("name, x, y\nA, 1, 2\n")


@pytest.mark.parametrize("typo", ["1o0", "abc", "1.0.5"])
def test_a_typo_in_the_first_row_of_a_headerless_file_rejects_that_row_alone(typo: str) -> None:
    """Issue 12 §8: the header is decided by content; `p1,1o0,2,3` is a data row with a bad x."""
    text = f"p1 {typo} 2 3\np2 100 2 3\np3 101 2 3\n"
    res = parse_points(text, source="tracker.txt")
    assert [r.name for r in res.records] == ["p2", "p3"]
    assert len(res.errors) == 1 and "line 1" in res.errors[0] and "column x" in res.errors[0]


def test_header_rows_are_told_from_data_rows_by_content() -> None:
    # a header with unit suffixes, one without a name column alias, and a row of words that is no header
    assert parse_points("Point;X[mm];Y[mm];Z[mm]\nA;1;2;3\n").records[0].name == "A"
    res = parse_points("p2,a,b,c\np3,1,2,3\n")
    assert [r.name for r in res.records] == ["p3"] and "column x: 'a'" in res.errors[0]
    with pytest.raises(PointFileError, match="no 'z' column"):
        parse_points("name, x, y\nA, 1, 2\n")


def test_the_stream_refuses_an_endless_line_without_buffering_it() -> None:
    """Issue 12 §7: a 100 MB line without a newline took 232 MB and 230 s; now it is refused at the
    limit, the rest of it discarded as it arrives, and the next line is read normally."""
    s = PointStream(max_line=65536)
    replies = []
    for _ in range(100):  # 100 MB, no newline: never more than the limit held
        replies += [r for _rec, r in s.feed(b"9" * 1_000_000)]
        assert len(s._buf) <= 65536
    replies += [r for rec, r in s.feed(b"\nP1 1 2 3\n")]
    assert replies[0].startswith("ERR line 1: longer than 65536 bytes") and len(replies) == 2
    assert replies[1] == "OK"
    assert len(s._buf) == 0


def test_the_stream_names_the_field_takes_a_header_units_in_any_case_and_the_last_line() -> None:
    s = PointStream()
    out = s.feed(b"# units: MM\np2,a,b,c\nname;X;Y;Z\nA;1;2;3\n# units: furlong\nB;4;5;6")
    replies = [r for _rec, r in out if r]  # the directive lines get no reply
    assert replies[0].startswith("ERR stream line 2") and "column x: 'a' is not a number" in replies[0]
    assert replies[1] == "OK header: name;X;Y;Z" and replies[2] == "OK"
    assert replies[3].startswith("ERR stream line 5: unknown unit 'furlong'")
    last = s.close()  # B had no newline before the disconnect
    assert last[0][1] == "OK" and last[0][0][0].name == "B"
    assert np.allclose(last[0][0][0].position, [0.004, 0.005, 0.006])  # still mm
    a = next(rec for rec, _r in out if rec)[0]
    assert a.name == "A" and np.allclose(a.position, [0.001, 0.002, 0.003])
