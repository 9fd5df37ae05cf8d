"""What every `hexapod` subcommand shares: the input checks, the geometry option, the report."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from hexapod_ros import json_out
from hexapod_ros.core.errors import GeometryError, RequestError
from hexapod_ros.core.model.cell_model import CellModel, load_cell_model
from hexapod_ros.core.model.orientation import matrix_to_tt
from hexapod_ros.resources import geometry_path


class CliError(RequestError):
    """Bad command-line input: printed as one line (or JSON), exit status 2."""


def require_finite(values: list[float], names: list[str]) -> None:
    bad = [f"{n}={v}" for n, v in zip(names, values, strict=False) if not math.isfinite(v)]
    if bad:
        raise CliError(f"non-finite input: {', '.join(bad)}")


def model_of(path: str | None) -> CellModel:
    """The --geometry file (default: the nominal MOOG FCS 5000E), loaded once by the one loader: its
    kinematics, and its actuator corrections (identity unless it is a calibrated model)."""
    try:
        return load_cell_model(geometry_path(path))
    except GeometryError as exc:
        raise CliError(str(exc)) from None


def pose_dict_mm_deg(position: np.ndarray, rotation: np.ndarray) -> dict[str, float]:
    """Pose as the CLI reports it: mm and T&T degrees."""
    phi, theta, sigma = matrix_to_tt(rotation)
    return {
        "x_mm": float(position[0] * 1e3), "y_mm": float(position[1] * 1e3), "z_mm": float(position[2] * 1e3),
        "phi_deg": float(np.degrees(phi)), "theta_deg": float(np.degrees(theta)), "sigma_deg": float(np.degrees(sigma)),
    }


def add_common(sp: argparse.ArgumentParser, geometry: bool = True) -> None:
    """--geometry FILE and --json, which every subcommand that reports numbers takes."""
    if geometry:
        sp.add_argument("--geometry", metavar="FILE", help="geometry YAML (default: nominal MOOG FCS 5000E)")
    sp.add_argument("--json", action="store_true", help="print one JSON object")


def progress_of(args: argparse.Namespace) -> Any:
    """A progress printer on stderr, or None with --json."""
    return None if args.json else (lambda msg: print(f"  {msg}", file=sys.stderr))


def report(args: argparse.Namespace, out: dict[str, Any], code: int, show: Callable[[dict[str, Any]], None]) -> int:
    """Print `out` as one JSON object (--json) or as text; return the exit status."""
    if args.json:
        print(json_out.dumps(out))
    else:
        show(out)
    return code
