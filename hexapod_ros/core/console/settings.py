"""The operator console's settings: its parameters, their defaults and units, and their checks, without ROS.

`CONSOLE_TABLE` is the one table of the console's parameters (core.parameters; the node declares exactly these);
`console_settings` checks a set of values and refuses a bad one naming the parameter and the value.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.parameters import ParamSpec, ParamTable

#: the console's parameters (the node declares exactly these); 'live': the jog's, read at each jog
CONSOLE_TABLE = ParamTable("operator_console", [
    ParamSpec("base_frame_id", "hexapod_base", "frame_id of the base frame in this node's messages", when="start"),
    ParamSpec("host", "127.0.0.1", "address to serve on (loopback by default; another needs the token)", when="start"),
    ParamSpec("port", 8080, "TCP port (0 = any free port)", low=0, high=65535, when="start"),
    ParamSpec("token", "", "refused: a parameter is readable by any node on the domain; use token_file or "
              "HEXAPOD_CONSOLE_TOKEN", when="start"),
    ParamSpec("token_file", "", "file (mode 0600) holding the token every command needs off loopback; drawn into it "
              "when absent ('' = $ROS_HOME/hexapod_ros/<node>.token, i.e. ~/.ros/hexapod_ros/operator_console.token); "
              "the environment's HEXAPOD_CONSOLE_TOKEN comes first", when="start"),
    ParamSpec("read_only", False, "refuse every command (monitoring only)", when="start"),
    ParamSpec("update_rate", 20.0, "the most snapshots a second the page gets (one per driver state: 20 Hz moving, "
              "5 Hz at rest; at least 4 Hz without)", "Hz", 1.0, 50.0, "start"),
    ParamSpec("geometry_file", "", "geometry YAML of the FK ('' = nominal)", when="start"),
    ParamSpec("work_frame", (0.0,) * 6, "[x, y, z (m), phi, theta, sigma (rad)] in the base frame (as the planner's)",
              "m, rad", length=6, when="start"),
    ParamSpec("tool_frame", (0.0,) * 6, "[x, y, z (m), phi, theta, sigma (rad)] in the platform frame: the pivot (as "
              "the planner's)", "m, rad", length=6, when="start"),
    ParamSpec("jog_linear_speed", 0.01, "of a jog along x, y, z", "m/s", 1e-6, 0.5, "live"),
    ParamSpec("jog_angular_speed", 0.02, "of a jog about an axis", "rad/s", 1e-6, 1.0, "live"),
    ParamSpec("jog_linear_acceleration", 0.05, "of a jog's start and stop", "m/s^2", 1e-6, 5.0, "live"),
    ParamSpec("jog_angular_acceleration", 0.1, "of a jog's start and stop", "rad/s^2", 1e-6, 10.0, "live"),
    ParamSpec("jog_max_travel", 0.3, "one continuous jog may go this far (m, or rad about an axis)", "m", 1e-6, 2.0,
              "live"),
    ParamSpec("jog_stream_rate", 50.0, "of the jog stream", "Hz", 5.0, 250.0, "start"),
    ParamSpec("jog_lead", 0.1, "each setpoint is stamped this far ahead", "s", 0.0, 0.5, "start"),
    ParamSpec("jog_hold_timeout", 0.4, "without a hold from the page this long a continuous jog ends (dead man)", "s",
              0.05, 5.0, "live"),
    ParamSpec("full_rate_signals", False, "subscribe the joint states (100 Hz) for leg lengths and forces at full "
              "rate (costs CPU)", when="start"),
    ParamSpec("bag_dir", "bags", "where recordings go", when="start"),
    ParamSpec("signal_seconds", 600.0, "of signals kept for plots and CSV", "s", 1.0, 7200.0, "start"),
])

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


def console_settings(values: Mapping[str, Any]) -> ConsoleSettings:
    """Check the console's parameter values (a mapping over CONSOLE_PARAMETERS); ConfigurationError naming
    the first bad one."""
    given = dict(values)
    v = CONSOLE_TABLE.validated({s.name: given.get(s.name, s.default) for s in CONSOLE_TABLE})
    if str(v["token"]):
        raise ConfigurationError("token: a parameter is readable by any node on the domain (get_parameters); give "
                                 "the token in a 0600 file (token_file) or in HEXAPOD_CONSOLE_TOKEN")
    return ConsoleSettings(
        host=str(v["host"]), port=int(v["port"]), token_file=str(v["token_file"]), read_only=bool(v["read_only"]),
        update_rate=v["update_rate"], geometry_file=str(v["geometry_file"]), work_frame=list(v["work_frame"]),
        tool_frame=list(v["tool_frame"]), stream_rate=v["jog_stream_rate"], lead=v["jog_lead"],
        full_rate_signals=bool(v["full_rate_signals"]), bag_dir=Path(str(v["bag_dir"])),
        signal_samples=int(v["signal_seconds"] * SIGNAL_SAMPLES_PER_SECOND))
