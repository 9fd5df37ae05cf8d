"""Pieces shared by the nodes: loading a geometry file into a kinematics model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hexapod_ros.core.geometry import GeometryError, load_geometry
from hexapod_ros.core.kinematics import Kinematics
from hexapod_ros.resources import default_geometry_file


@dataclass
class Model:
    """A loaded geometry, its kinematics and the file it came from."""

    kin: Kinematics
    path: Path


def load_model(path: str) -> Model:
    """Load a geometry file (empty = nominal MOOG 5000E) into a kinematics model; GeometryError on refusal."""
    p = Path(path) if path else default_geometry_file()
    geom = load_geometry(p)
    try:
        kin = Kinematics(geom)
    except ValueError as exc:
        raise GeometryError(f"geometry file '{p}': {exc}") from None
    return Model(kin, p.resolve())
