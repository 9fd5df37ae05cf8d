"""A node's ParamTable (core.parameters) on rclpy: declared from the table, read and checked whole at configure, live
updates checked and refused by name, the `--help` listing."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.parameters import ParamSpec, ParamTable

#: parameters every rclpy node has (not a node's own)
RCLPY_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def _descriptor(spec: ParamSpec) -> Any:
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    unit = f" [{spec.unit}]" if spec.unit else ""
    bounds = f" {spec.bounds_text()}" if spec.bounds_text() else ""
    when = {"live": "; settable at run time", "configure": "; read at configure",
            "start": "; fixed at start-up"}[spec.when]
    desc = ParameterDescriptor(description=f"{spec.description}{unit}{bounds}{when}", read_only=spec.when == "start")
    # rclpy's own range only on what changes at run time (ros2 param describe shows it); the rest is checked by
    # the table, with a message naming the parameter, at start-up and at configure
    if spec.when == "live" and spec.low is not None and spec.high is not None:
        if spec.kind == "float":
            desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                            step=0.0)]
        elif spec.kind == "int":
            desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return desc


def declare_table(node: Any, table: ParamTable) -> list[str]:
    """Declare every parameter of `table` on `node`. A value given at start-up (-p, a parameters file) that the table
    refuses raises ConfigurationError naming it (the node exits 2 saying so). Returns the names given at start-up that
    are not the node's (the caller refuses or warns)."""
    overrides = {name: p.value for name, p in getattr(node, "_parameter_overrides", {}).items()}
    for spec in table:
        if spec.name in overrides:
            value = overrides[spec.name]
            if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            why = spec.check(value)
            if why:
                raise ConfigurationError(f"{table.node}: {why}")
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        if spec.kind == "float" and spec.name in overrides and isinstance(overrides[spec.name], int):
            # an integer given for a float parameter (-p rate:=5): taken as the float it means
            from rclpy.parameter import Parameter

            node._parameter_overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE,
                                                             float(overrides[spec.name]))
        node.declare_parameter(spec.name, default, _descriptor(spec))
    known = set(table.names) | RCLPY_PARAMETERS | {"base_frame_id"}
    return sorted(n for n in overrides if n not in known)


def table_values(node: Any, table: ParamTable) -> dict[str, Any]:
    """Every parameter of `table` as the node holds it now, checked (ConfigurationError naming the first refused)."""
    return table.validated({s.name: node.get_parameter(s.name).value for s in table})


def check_changes(table: ParamTable, changes: dict[str, Any]) -> str:
    """'' when every change of a parameter of `table` is a valid value of it, else why the first is not (naming it and
    the value); names not in the table are not judged here."""
    for name, value in changes.items():
        if name in table:
            spec = table[name]
            if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            why = spec.check(value)
            if why:
                return why
    return ""


def read_base_frame_id(node: Any) -> str:
    """The `base_frame_id` a table declared: the frame id of everything the node stamps in the base frame."""
    value = str(node.get_parameter("base_frame_id").value).strip()
    if not value:
        raise ConfigurationError("base_frame_id must not be empty")
    return value


def on_set_parameters(table: ParamTable, configured: Callable[[], bool],
                      apply_live: Callable[[dict[str, Any]], str]) -> Callable[[list[Any]], Any]:
    """The set-parameters callback of a node with `table`: each value checked against its spec (refused naming it);
    a parameter read at configure refused while `configured()`; the live ones of a configured node handed to
    `apply_live` as one change ('' applied, else why refused). Anything goes while unconfigured (read at configure)."""

    def callback(params: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        changes = {p.name: p.value for p in params}
        why = check_changes(table, changes)
        if why:
            return SetParametersResult(successful=False, reason=why)
        if not configured():
            return SetParametersResult(successful=True)
        fixed = sorted(n for n in changes if n in table and table[n].when != "live")
        if fixed:
            return SetParametersResult(successful=False, reason=f"{', '.join(fixed)}: read when {table.node} is "
                                       "configured; deactivate and clean up, then configure again")
        live = {n: v for n, v in changes.items() if n in table}
        if not live:
            return SetParametersResult(successful=True)
        why = apply_live(live)
        return SetParametersResult(successful=not why, reason=why)

    return callback


def print_help_and_exit(table: ParamTable, argv: list[str] | None = None) -> None:
    """`<node> --help` (before any --ros-args): the table's listing on stdout, exit 0."""
    args = sys.argv[1:] if argv is None else argv
    head = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "--help" in head or "-h" in head:
        sys.stdout.write(table.listing())
        raise SystemExit(0)
