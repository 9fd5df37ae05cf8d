"""The operator console's settings in core (core.console.settings): defaults, checks, refusals naming the value."""

from __future__ import annotations

import pytest

from hexapod_ros.core.console.settings import CONSOLE_TABLE, SIGNAL_SAMPLES_PER_SECOND, console_settings
from hexapod_ros.core.errors import ConfigurationError


def test_the_defaults_are_accepted_as_documented() -> None:
    cfg = console_settings({})
    assert (cfg.host, cfg.port, cfg.update_rate, cfg.stream_rate, cfg.lead) == ("127.0.0.1", 8080, 20.0, 50.0, 0.1)
    assert cfg.signal_samples == int(600.0 * SIGNAL_SAMPLES_PER_SECOND)
    assert all(spec.description for spec in CONSOLE_TABLE)


@pytest.mark.parametrize(("name", "value"), [
    ("jog_stream_rate", 4.9), ("jog_stream_rate", 251.0), ("jog_stream_rate", float("nan")), ("jog_lead", -0.01),
    ("jog_lead", 0.51), ("signal_seconds", 0.5), ("signal_seconds", 7201.0), ("signal_seconds", float("inf")),
    ("update_rate", 0.0),
])
def test_a_value_out_of_range_is_refused_naming_the_parameter_and_the_value(name: str, value: float) -> None:
    with pytest.raises(ConfigurationError, match=rf"^{name} must be in .* got {value}$"):
        console_settings({name: value})


@pytest.mark.parametrize(("name", "value"), [("jog_stream_rate", 5.0), ("jog_stream_rate", 250.0), ("jog_lead", 0.0),
                                             ("jog_lead", 0.5), ("signal_seconds", 1.0), ("signal_seconds", 7200.0)])
def test_the_range_ends_are_accepted(name: str, value: float) -> None:
    console_settings({name: value})


def test_a_token_given_as_a_parameter_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="token: a parameter is readable"):
        console_settings({"token": "secret"})
