"""The operator console's settings: its parameters, their defaults and units, and their checks, without ROS.

`CONSOLE_PARAMETERS` is the one table of the console's parameters (the node declares exactly these);
`console_settings` checks a set of values and refuses a bad one naming the parameter and the value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hexapod_ros.core.errors import ConfigurationError

#: name -> (default, description with its unit, read-only, (low, high) range or None)
CONSOLE_PARAMETERS: dict[str, tuple[Any, str, bool, tuple[float, float] | None]] = {
    "host": ("127.0.0.1", "address to serve on (loopback by default)", True, None),
    "port": (8080, "TCP port (0 = any free port)", True, (0, 65535)),
    "token": ("", "refused: a parameter is readable by any node on the domain; use token_file or "
                  "HEXAPOD_CONSOLE_TOKEN", True, None),
    "token_file": ("", "file (mode 0600) holding the token every command needs off loopback; drawn into it when "
                       "absent ('' = $ROS_HOME/hexapod_ros/<node>.token); the environment's HEXAPOD_CONSOLE_TOKEN "
                       "comes first", True, None),
    "read_only": (False, "refuse every command (monitoring only)", True, None),
    "update_rate": (20.0, "Hz, the most snapshots a second the page gets (one per driver state: 20 Hz moving, "
                          "5 Hz at rest; at least 4 Hz without)", True, (1.0, 50.0)),
    "geometry_file": ("", "geometry YAML of the FK ('' = nominal)", True, None),
    "work_frame": ([0.0] * 6, "[x, y, z (m), phi, theta, sigma (rad)] in the base frame (as the planner's)",
                   True, None),
    "tool_frame": ([0.0] * 6, "[x, y, z (m), phi, theta, sigma (rad)] in the platform frame: the pivot (as the "
                              "planner's)", True, None),
    "jog_linear_speed": (0.01, "m/s", False, None),
    "jog_angular_speed": (0.02, "rad/s", False, None),
    "jog_linear_acceleration": (0.05, "m/s^2", False, None),
    "jog_angular_acceleration": (0.1, "rad/s^2", False, None),
    "jog_max_travel": (0.3, "m (or rad) one continuous jog may go", False, None),
    "jog_stream_rate": (50.0, "Hz of the jog stream, in [5, 250]", True, None),
    "jog_lead": (0.1, "s each setpoint is stamped ahead, in [0, 0.5]", True, None),
    "jog_hold_timeout": (0.4, "s without a hold from the page ends a continuous jog (dead man)", False, None),
    "full_rate_signals": (False, "subscribe the joint states (100 Hz) for leg lengths and forces at full rate "
                                 "(costs CPU)", True, None),
    "bag_dir": ("bags", "where recordings go", True, None),
    "signal_seconds": (600.0, "s of signals kept for plots and CSV, in [1, 7200]", True, None),
}

#: joint states come at up to 100 Hz: the signal store keeps this many samples a second
SIGNAL_SAMPLES_PER_SECOND = 110


@dataclass(frozen=True)
class ConsoleSettings:
    """The read-only settings the console starts with (the jog's live ones are read at each jog)."""

    host: str
    port: int
    token_file: str
    read_only: bool
    update_rate: float  # Hz
    geometry_file: str
    work_frame: list[float]
    tool_frame: list[float]
    stream_rate: float  # Hz of the jog stream
    lead: float  # s
    full_rate_signals: bool
    bag_dir: Path
    signal_samples: int  # the signal store's capacity


def _in(name: str, value: float, lo: float, hi: float, unit: str) -> float:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ConfigurationError(f"{name} must be in [{lo:g}, {hi:g}] {unit}, got {value}")
    return value


def console_settings(values: Mapping[str, Any]) -> ConsoleSettings:
    """Check the console's parameter values (a mapping over CONSOLE_PARAMETERS); ConfigurationError naming
    the first bad one."""
    v = {name: values.get(name, default) for name, (default, *_rest) in CONSOLE_PARAMETERS.items()}
    if str(v["token"]):
        raise ConfigurationError("token: a parameter is readable by any node on the domain (get_parameters); give "
                                 "the token in a 0600 file (token_file) or in HEXAPOD_CONSOLE_TOKEN")
    seconds = _in("signal_seconds", float(v["signal_seconds"]), 1.0, 7200.0, "s")
    return ConsoleSettings(
        host=str(v["host"]), port=int(v["port"]), token_file=str(v["token_file"]), read_only=bool(v["read_only"]),
        update_rate=_in("update_rate", float(v["update_rate"]), 1.0, 50.0, "Hz"),
        geometry_file=str(v["geometry_file"]), work_frame=[float(x) for x in v["work_frame"]],
        tool_frame=[float(x) for x in v["tool_frame"]],
        stream_rate=_in("jog_stream_rate", float(v["jog_stream_rate"]), 5.0, 250.0, "Hz"),
        lead=_in("jog_lead", float(v["jog_lead"]), 0.0, 0.5, "s"),
        full_rate_signals=bool(v["full_rate_signals"]), bag_dir=Path(str(v["bag_dir"])),
        signal_samples=int(seconds * SIGNAL_SAMPLES_PER_SECOND))
