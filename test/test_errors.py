"""One error family: every refusal of the project is a HexapodError; bugs are not caught as refusals."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path
from typing import Any

import pytest

from hexapod_ros.core import errors

PACKAGE = Path(__file__).resolve().parent.parent / "hexapod_ros"
BUILTIN_REFUSALS = {"ValueError", "TypeError", "KeyError", "IndexError", "AttributeError"}


def _raises_and_handlers(path: Path) -> tuple[list[tuple[int, str]], list[tuple[int, list[str]]]]:
    tree = ast.parse(path.read_text(), str(path))
    raises, handlers = [], []
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name):
                raises.append((node.lineno, exc.id))
        elif isinstance(node, ast.ExceptHandler) and node.type is not None:
            types = node.type.elts if isinstance(node.type, ast.Tuple) else [node.type]
            handlers.append((node.lineno, [t.id for t in types if isinstance(t, ast.Name)]))
    return raises, handlers


def test_every_error_class_is_in_the_family() -> None:
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass) if c.__module__ == errors.__name__]
    assert len(classes) >= 13
    assert all(issubclass(c, errors.HexapodError) for c in classes)
    # the family is not a ValueError: catching it cannot swallow a bug of numpy or of ours
    assert not issubclass(errors.HexapodError, ValueError)
    for name in ("GeometryError", "RequestError", "PlanningError", "WorkspaceError", "CalibrationError",
                 "MetrologyError", "BagError", "ConfigurationError"):
        assert issubclass(getattr(errors, name), errors.HexapodError)


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_the_project_raises_only_its_own_errors_for_refusals(path: Path) -> None:
    """No `raise ValueError(...)` and friends anywhere in the package: a refusal is a HexapodError."""
    raises, _ = _raises_and_handlers(path)
    bad = [(line, name) for line, name in raises if name in BUILTIN_REFUSALS]
    assert not bad, f"{path.relative_to(PACKAGE)} raises built-in errors as refusals: {bad}"


@pytest.mark.parametrize("path", sorted((PACKAGE / "nodes").glob("*.py")), ids=lambda p: p.name)
def test_nodes_do_not_catch_bugs_as_refusals(path: Path) -> None:
    """A node answers a HexapodError with its message; a TypeError or a ValueError of its own code is
    a bug and must reach the log with its traceback, so no handler in nodes/ names them."""
    _, handlers = _raises_and_handlers(path)
    bad = [(line, names) for line, names in handlers if set(names) & {"ValueError", "TypeError"}]
    assert not bad, f"nodes/{path.name} catches built-in errors: {bad}"


def test_a_refusal_names_the_field_and_the_value() -> None:
    from hexapod_ros.core.model.orientation import normalise_quaternion

    with pytest.raises(errors.RequestError, match=r"pose\.orientation.*nan"):
        normalise_quaternion([float("nan"), 0.0, 0.0, 1.0], field="pose.orientation")


def test_the_cells_failures_are_in_the_family_and_the_cli_exits_1_for_them(monkeypatch: pytest.MonkeyPatch,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 28 §5: a service that does not answer and a step that fails are HexapodErrors (CellError); the CLI
    says so in one line and exits 1 (the cell failed), not 2 (bad input)."""
    import argparse

    from hexapod_ros.cli import app
    from hexapod_ros.core.errors import CellError, HexapodError, ServiceUnanswered, StepFailed
    from hexapod_ros.nodes import calibration, common

    assert issubclass(ServiceUnanswered, CellError) and issubclass(StepFailed, CellError)
    assert issubclass(CellError, HexapodError) and not issubclass(CellError, RuntimeError)
    assert common.ServiceUnanswered is ServiceUnanswered and calibration.StepFailed is StepFailed

    def failing(_args: argparse.Namespace) -> int:
        raise ServiceUnanswered("/hexapod/calibration/base_joints: no answer within 60 s")

    def parser(*_args: Any, **_kwargs: Any) -> argparse.ArgumentParser:
        p = argparse.ArgumentParser(prog="hexapod")
        sub = p.add_subparsers(dest="command", required=True)
        sub.add_parser("probe").set_defaults(run=failing)
        return p

    monkeypatch.setattr(app, "build_parser", parser)
    assert app.main(["probe"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == "hexapod probe: /hexapod/calibration/base_joints: no answer within 60 s"
