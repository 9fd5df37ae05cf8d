"""Parameters declared once (core.parameters, nodes.driver_tables): each driver's table checks type and bounds naming
the parameter and the value, says when each is read, lists itself for --help, and is what docs/nodes.md shows."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import CONFIG, VENV_BIN
from hexapod_ros.core.console.settings import CONSOLE_TABLE
from hexapod_ros.core.controller.drive import DriveStateMachine
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.parameters import ParamSpec, ParamTable
from hexapod_ros.nodes.driver_tables import LINUXCNC_TABLE, LIVE_ACTUATOR_PARAMS, SIM_TABLE, SIMULATOR_ONLY_PARAMS
from hexapod_ros.nodes.tables import (
    CALIBRATION_TABLE,
    GUARD_TABLE,
    KINEMATICS_TABLE,
    PLANNER_TABLE,
    RECORDER_TABLE,
    TRACKER_TABLE,
)

REPO = CONFIG.parent


def test_a_value_out_of_bounds_or_of_the_wrong_type_is_refused_naming_parameter_and_value() -> None:
    spec = SIM_TABLE["batch_period"]
    assert spec.check(0.02) == "" and spec.check(0.05) == "" and spec.check(0.001) == ""  # bounds are inclusive
    assert spec.check(0.5) == "batch_period must be in [0.001, 0.05] s, got 0.5"
    assert spec.check(math.nan) == "batch_period must be in [0.001, 0.05] s, got nan"
    assert SIM_TABLE["seed"].check(-1) == "seed must be >= 0, got -1"
    assert spec.check("fast") == "batch_period must be of type float, got 'fast'"
    assert spec.check(True) == "batch_period must be of type float, got True"  # a bool is no number here
    assert SIM_TABLE["seed"].check(1.5) == "seed must be of type int, got 1.5"
    assert SIM_TABLE["initial_lengths"].check([1.3] * 5).startswith("initial_lengths must have 6 values (m)")
    assert SIM_TABLE.check("stream_lead", 0.1) == "stream_lead: not a parameter of joint_driver_sim"
    with pytest.raises(ConfigurationError, match=r"servo_rate must be in \[500, 10000\] Hz, got 100.0"):
        SIM_TABLE.validated({**{s.name: s.default for s in SIM_TABLE}, "servo_rate": 100.0})


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6))
def test_a_bound_binds_exactly_where_it_is_written(value: float) -> None:
    spec = LINUXCNC_TABLE["stream_lead"]  # [0.02, 1] s
    assert (spec.check(value) == "") == (0.02 <= value <= 1.0)


def test_each_driver_has_its_own_parameters_and_the_live_ones_are_the_state_machines() -> None:
    live_sim = set(SIM_TABLE.named("live"))
    assert live_sim == set(DriveStateMachine.LIVE_PARAMS) | {f"actuator.{n}" for n in LIVE_ACTUATOR_PARAMS}
    assert set(LINUXCNC_TABLE.named("live")) == set(DriveStateMachine.LIVE_PARAMS)  # LinuxCNC's gains are its own
    assert not any(n.startswith("actuator.") for n in LINUXCNC_TABLE.names)
    assert {"servo_rate", "batch_period", "idle_batch_period", "initial_lengths"} <= SIMULATOR_ONLY_PARAMS
    assert {"stream_lead", "bridge_period"}.isdisjoint(SIM_TABLE.names)
    for table in (SIM_TABLE, LINUXCNC_TABLE):  # the topics and the key: fixed at start-up (read-only)
        assert {"command_topic", "trajectory_topic", "joint_state_topic", "seal_key_file"} <= set(table.named("start"))


def test_a_table_refuses_a_default_outside_its_own_bounds_and_a_name_twice() -> None:
    with pytest.raises(ConfigurationError, match="its own default"):
        ParamSpec("rate", 5.0, "a rate", "Hz", 10.0, 20.0)
    with pytest.raises(ConfigurationError, match="declared twice: rate"):
        ParamTable("n", [ParamSpec("rate", 5.0, "a"), ParamSpec("rate", 6.0, "b")])


def test_docs_nodes_md_shows_the_tables_the_nodes_declare() -> None:
    res = subprocess.run([sys.executable, str(REPO / "tools" / "param_docs.py"), "--check"], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    text = (REPO / "docs" / "nodes.md").read_text()
    for table in ALL:
        assert table.markdown() in text


ALL = [SIM_TABLE, LINUXCNC_TABLE, KINEMATICS_TABLE, GUARD_TABLE, PLANNER_TABLE, RECORDER_TABLE, CONSOLE_TABLE,
       TRACKER_TABLE, CALIBRATION_TABLE]


def test_choices_and_string_lists_are_checked() -> None:
    assert KINEMATICS_TABLE["joint_state_reliability"].check("sometimes") == (
        "joint_state_reliability must be one of 'reliable', 'best_effort', got 'sometimes'")
    assert RECORDER_TABLE["topics"].check(["a", "b"]) == ""
    assert RECORDER_TABLE["topics"].check([1.0]) == "topics must be of type string[], got [1.0]"
    assert PLANNER_TABLE["work_frame"].check([0.0] * 6) == "" and PLANNER_TABLE["work_frame"].check([0.0] * 3)


@pytest.mark.parametrize("table", ALL, ids=lambda t: t.node)
def test_help_lists_every_parameter_and_starts_nothing(table: ParamTable) -> None:
    res = subprocess.run([str(VENV_BIN / table.node), "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    for spec in table:
        assert f"  {spec.name} ({spec.kind}" in res.stdout
    assert res.stdout == table.listing()
