"""Geometry loading: the nominal MOOG 5000E and every refusal the loader owes its users."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import CONFIG, DATA
from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.geometry import HexapodGeometry, load_geometry, save_geometry
from hexapod_ros.core.model.kinematics import Kinematics


def nominal_dict() -> dict[str, Any]:
    return yaml.safe_load((CONFIG / "moog_5000e.yaml").read_text())


def write(tmp_path: Path, data: Any) -> Path:
    p = tmp_path / "geom.yaml"
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def test_nominal_table1_corrected(nominal: HexapodGeometry) -> None:
    assert nominal.base_joints.shape == (6, 3) and nominal.platform_joints.shape == (6, 3)
    # three-fold symmetry radii of the corrected Table 1 (README "Geometry files"; SI inside)
    np.testing.assert_allclose(np.linalg.norm(nominal.base_joints, axis=1), 1.0743, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(nominal.platform_joints, axis=1), 0.8226, atol=1e-4)
    np.testing.assert_allclose(nominal.base_joints.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(nominal.stroke_min, 1.143)
    np.testing.assert_allclose(nominal.stroke_max, 1.651)
    np.testing.assert_allclose(nominal.stroke_range, 0.508)


def test_home_all_legs_mid_stroke(kin: Kinematics) -> None:
    """All legs at 1397 mm put P at z = 1176.9 mm (README "Geometry files")."""
    assert abs(kin.home_position[2] - 1.1769) < 1e-4
    np.testing.assert_allclose(kin.leg_lengths(kin.home_position, kin.home_rotation)[0], 1.397, atol=1e-12)


def test_table1_as_printed_is_refused() -> None:
    with pytest.raises(GeometryError) as exc:
        load_geometry(DATA / "table1_as_printed.yaml")
    msg = str(exc.value)
    assert "cannot be assembled" in msg and "leg_1" in msg and "1664.3 mm" in msg


def mutate(path: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(nominal_dict())
    keys = path.split(".")
    tgt = d
    for k in keys[:-1]:
        tgt = tgt[k]
    if value is KeyError:
        del tgt[keys[-1]]
    else:
        tgt[keys[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("base_joints.leg_2", [-1066.8, 127.0, 0.0], "duplicate joint centres: leg_1/leg_2"),
        ("platform_joints.leg_3", [812.8, 127.0, 300.0], "off the best-fit plane"),
        ("base_joints.leg_4", [643.382, float("nan"), 0.0], "non-finite"),
        ("base_joints.leg_4", [643.382, 0.0], "6 x 3"),
        ("base_joints.leg_7", [0.0, 0.0, 0.0], "unknown ['leg_7']"),
        ("platform_joints.leg_5", KeyError, "missing ['leg_5']"),
        ("leg_length.min", 1651.0, "min stroke must be below max stroke"),
        ("leg_length.max", [1651.0, 1651.0, 1000.0, 1651.0, 1651.0, 1651.0], "leg_3: min 1143.000 mm >= max"),
        ("leg_length.max", float("inf"), "non-finite"),
        ("leg_length", KeyError, "missing required key 'leg_length'"),
        ("units", KeyError, "units"),
        ("units.length", "furlong", "unknown unit 'furlong'"),
        ("leg_length", {"min": 600.0, "max": 700.0}, "cannot be assembled"),
    ],
)
def test_bad_geometry_refused_with_reason(tmp_path: Path, path: str, value: Any, needle: str) -> None:
    with pytest.raises(GeometryError) as exc:
        load_geometry(write(tmp_path, mutate(path, value)))
    assert needle in str(exc.value)


def test_unreadable_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(GeometryError, match="cannot read"):
        load_geometry(tmp_path / "missing.yaml")
    with pytest.raises(GeometryError, match="not valid YAML"):
        load_geometry(write(tmp_path, "base_joints: [1, 2\n"))
    with pytest.raises(GeometryError, match="mapping at top level"):
        load_geometry(write(tmp_path, "- 1\n- 2\n"))


def test_units_are_honoured_and_save_round_trips(tmp_path: Path, nominal: HexapodGeometry) -> None:
    d = nominal_dict()
    d["units"]["length"] = "m"
    for group in ("base_joints", "platform_joints"):
        d[group] = {k: [v * 1e-3 for v in xyz] for k, xyz in d[group].items()}
    d["leg_length"] = {"min": 1.143, "max": 1.651}
    g = load_geometry(write(tmp_path, d))
    np.testing.assert_allclose(g.base_joints, nominal.base_joints, atol=1e-15)
    out = tmp_path / "saved.yaml"
    save_geometry(nominal, out, header="round trip")
    g2 = load_geometry(out)
    np.testing.assert_allclose(g2.platform_joints, nominal.platform_joints, atol=1e-15)
    np.testing.assert_allclose(g2.stroke_max, nominal.stroke_max)
