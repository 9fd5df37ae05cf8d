"""Issue 28 §2: one loader (load_cell_model) and one wrapper (CellModel) of a geometry file for the nodes and the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.calibrated_model import (
    ActuatorCorrection,
    CalibratedModel,
    ThermalCompensation,
    save_calibrated,
)
from hexapod_ros.core.model.cell_model import CellTemperature, load_cell_model
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.resources import default_geometry_file, geometry_path

REAL = np.array([[1.40, 1.38, 1.41, 1.39, 1.42, 1.40], [1.50, 1.48, 1.51, 1.49, 1.52, 1.50]])


def _calibrated(tmp_path: Path, thermal: ThermalCompensation | None) -> Path:
    offset = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.5]) * 1e-3
    gain = np.array([1e-4, -2e-4, 0.0, 5e-5, 0.0, -1e-4])
    model = CalibratedModel(load_geometry(default_geometry_file()), ActuatorCorrection(offset, gain),
                            Rigid.identity(), np.zeros((0, 3)), {"method": "test"}, thermal)
    path = tmp_path / "model.yaml"
    save_calibrated(model, path)
    return path


def test_an_uncalibrated_file_passes_lengths_as_they_are() -> None:
    model = load_cell_model(geometry_path(""))
    assert model.path == default_geometry_file().resolve()
    assert not model.is_calibrated
    assert np.array_equal(model.command(REAL), REAL) and np.array_equal(model.real(REAL), REAL)
    assert model.kin.geometry.name == load_geometry(default_geometry_file()).name


def test_a_calibrated_file_converts_by_its_corrections_and_the_temperature(tmp_path: Path) -> None:
    alpha = 11.5e-6
    reading = CellTemperature()
    model = load_cell_model(_calibrated(tmp_path, ThermalCompensation(alpha, 20.0)), reading)
    assert model.is_calibrated
    offset = np.array([1.0, -2.0, 0.5, 0.0, 3.0, -1.5]) * 1e-3
    gain = np.array([1e-4, -2e-4, 0.0, 5e-5, 0.0, -1e-4])
    # the oracle: the file's model written out by hand, real = (offset + (1 + gain) * actuator) * (1 + alpha dT)
    assert np.allclose(model.command(REAL), (REAL - offset) / (1 + gain), atol=1e-12)  # no reading: as calibrated
    reading.value = 30.0
    expected = (REAL / (1 + alpha * 10.0) - offset) / (1 + gain)
    assert np.allclose(model.command(REAL), expected, atol=1e-12)
    assert np.allclose(model.real(model.command(REAL)), REAL, atol=1e-12)


def test_a_bad_file_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: nothing\n")
    with pytest.raises(GeometryError, match=r"bad\.yaml"):
        load_cell_model(bad)
