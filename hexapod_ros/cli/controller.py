"""`hexapod controller-config linuxcnc`: a LinuxCNC machine configuration written from the cell's model;
`hexapod controller-config linuxcnc-driver`: LinuxCNC as the cell's joint driver (joint_driver_linuxcnc)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import json_out
from hexapod_ros.cli.common import CliError
from hexapod_ros.core.errors import HexapodError
from hexapod_ros.resources import config_dir, default_geometry_file

#: the cell parameters the controller's speed limits come from (the planner's, SI)
LIMIT_KEYS = ("leg_velocity", "leg_acceleration", "linear_velocity", "linear_acceleration", "angular_velocity",
              "angular_acceleration")


def motion_limits(params_file: str | None) -> Any:
    """The trajectory planner's limits in a cell parameters file (default config/cell.yaml)."""
    from hexapod_ros.core.config_file import read_yaml_file
    from hexapod_ros.core.controller.linuxcnc_config import MotionLimits

    path = Path(params_file) if params_file else config_dir() / "cell.yaml"
    try:
        data = read_yaml_file(path, "cell parameters file")
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    section = None
    if isinstance(data, dict):
        for key, value in data.items():
            if str(key).rsplit("/", 1)[-1] == "trajectory_planner" and isinstance(value, dict):
                section = value.get("ros__parameters")
    if not isinstance(section, dict):
        raise CliError(f"cell parameters file '{path}': no trajectory_planner section with ros__parameters")
    missing = [k for k in LIMIT_KEYS if k not in section]
    if missing:
        raise CliError(f"cell parameters file '{path}': trajectory_planner lacks {', '.join(missing)}")
    try:
        return MotionLimits(**{k: section[k] for k in LIMIT_KEYS})
    except HexapodError as exc:
        raise CliError(f"cell parameters file '{path}': {exc}") from None


def _write(config: Any, out: Path, force: bool) -> Path:
    """Write a configuration into `out` (refused: a file there, or a configuration already without --force)."""
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and (out / config.ini_name).exists() and not force:
        raise CliError(f"--out {out}: holds a configuration already ({config.ini_name}); --force replaces it")
    path: Path = config.write(out)
    return path


def run_controller_config(args: Any) -> int:
    from hexapod_ros.core.controller.linuxcnc_config import (
        controller_model_from_as_built,
        controller_model_from_calibrated,
        linuxcnc_config,
    )
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    if args.controller == "linuxcnc-driver":
        return _run_driver_config(args)
    if args.model and args.as_built:
        raise CliError("give --model or --as-built, not both (the controller holds one model)")
    temp = args.temperature_c
    if temp is not None and not np.isfinite(temp):
        raise CliError(f"--temperature-c must be a finite number of deg C, got {temp}")
    try:
        if args.as_built:
            model = controller_model_from_as_built(load_as_built(args.as_built), temp)
        else:
            model = controller_model_from_calibrated(load_calibrated(args.model or default_geometry_file()), temp)
        config = linuxcnc_config(model, motion_limits(args.params_file), display=args.display or "")
    except CliError:
        raise
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    ini = _write(config, Path(args.out), bool(args.force))
    summary = {"ini": str(ini), "model": model.description, "files": sorted(config.files),
               "display": args.display or "none (headless)"}
    if args.json:
        print(json_out.dumps(summary))
    else:
        print(f"LinuxCNC configuration for {model.description}")
        print(f"  start it:  linuxcnc {ini}   (as root: see docs/linuxcnc.md)")
        print(f"  files:     {', '.join(sorted(config.files))}")
    return 0


def _run_driver_config(args: Any) -> int:
    """The driver configuration over the stroke of --model (default nominal): joint N = leg N+1's drive length."""
    from hexapod_ros.core.controller.linuxcnc_driver_config import linuxcnc_driver_config
    from hexapod_ros.core.model.geometry import load_geometry

    if args.as_built or args.temperature_c is not None:
        raise CliError("linuxcnc-driver: --as-built and --temperature-c do not apply (the driver streams the lengths "
                       "the guard checked; the model stays in hexapod_ros)")
    try:
        geometry = load_geometry(args.model or default_geometry_file())
        config = linuxcnc_driver_config(geometry, display=args.display or "")
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    ini = _write(config, Path(args.out), bool(args.force))
    summary = {"ini": str(ini), "stroke_of": geometry.name, "files": sorted(config.files),
               "display": args.display or "none (headless)"}
    if args.json:
        print(json_out.dumps(summary))
    else:
        print(f"LinuxCNC as the joint driver, over the stroke of {geometry.name}")
        print(f"  start it:  linuxcnc {ini}   (as root: see docs/linuxcnc.md), then: ros2 run hexapod_ros joint_driver_linuxcnc")
        print(f"  files:     {', '.join(sorted(config.files))}")
    return 0


def register(sub: Any) -> None:
    cc = sub.add_parser("controller-config", help="a motion controller's configuration written from the cell's model "
                        "(LinuxCNC: INI, HAL, compensation tables)")
    cc.add_argument("controller", choices=["linuxcnc", "linuxcnc-driver"],
                    help="linuxcnc: LinuxCNC 2.9 with genhexkins and the model (G-code in world coordinates); "
                    "linuxcnc-driver: LinuxCNC as the cell's joint driver (joint_driver_linuxcnc streams the legs)")
    cc.add_argument("--model", metavar="FILE", help="geometry or calibrated model YAML (default: nominal MOOG FCS 5000E)")
    cc.add_argument("--as-built", metavar="FILE", help="an as-built cell YAML instead: its true geometry and actuator "
                    "errors as the model (what a perfect calibration gives)")
    cc.add_argument("--temperature-c", type=float, metavar="DEG_C",
                    help="the cell temperature (deg C) the model's thermal compensation is applied at (LinuxCNC's "
                    "tables are fixed: write the configuration again when it changes)")
    cc.add_argument("--params-file", metavar="FILE", help="cell parameters file the speed limits come from "
                    "(trajectory_planner section; default config/cell.yaml)")
    cc.add_argument("--display", metavar="NAME", help="a LinuxCNC display (axis, gmoccapy, ...); default none: headless")
    cc.add_argument("--out", metavar="DIR", required=True, help="directory to write the configuration into")
    cc.add_argument("--force", action="store_true", help="replace a configuration already in --out")
    cc.add_argument("--json", action="store_true", help="print one JSON object")
    cc.set_defaults(run=run_controller_config)
