"""The `hexapod` command as a user runs it (a subprocess), mm and degrees at the edge."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DATA, VENV_BIN


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(VENV_BIN / "hexapod"), *args], capture_output=True, text=True, timeout=60)


def test_ik_json_keys_and_values() -> None:
    res = run("ik", "0", "0", "1176.9", "0", "0", "0", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["reachable"] is True and len(out["lengths_mm"]) == 6
    assert all(abs(v - 1397.0) < 0.1 for v in out["lengths_mm"])
    assert out["jacobian_det_sign"] in (-1, 1)


def test_ik_unreachable_names_legs() -> None:
    out = json.loads(run("ik", "0", "0", "700", "0", "0", "0", "--json").stdout)
    assert out["reachable"] is False and len(out["violations"]) == 6
    assert "leg_1 stroke" in out["violations"][0]


def test_ik_fk_round_trip_in_mm_deg() -> None:
    ik = json.loads(run("ik", "30", "-20", "1250", "45", "8", "-3", "--json").stdout)
    fk_res = run("fk", *[repr(v) for v in ik["lengths_mm"]], "--json")
    assert fk_res.returncode == 0
    fk = json.loads(fk_res.stdout)
    assert fk["success"] and fk["iterations"] <= 6 and fk["residual_mm"] < 1e-9
    pose = fk["pose"]
    for key, ref in (("x_mm", 30), ("y_mm", -20), ("z_mm", 1250), ("phi_deg", 45), ("theta_deg", 8), ("sigma_deg", -3)):
        assert abs(pose[key] - ref) < 1e-6, (key, pose[key])


def test_negative_tilt_is_canonicalised() -> None:
    out = json.loads(run("ik", "0", "0", "1200", "30", "-5", "0", "--json").stdout)
    assert abs(out["pose"]["theta_deg"] - 5.0) < 1e-12 and abs(out["pose"]["phi_deg"] - (-150.0)) < 1e-9


def test_bad_input_is_a_clear_error() -> None:
    res = run("ik", "0", "0", "nan", "0", "0", "0")
    assert res.returncode == 2 and "Z=nan" in res.stderr and "Traceback" not in res.stderr
    res = run("fk", "1400", "1400", "1400", "1400", "1400", "1800", "--json")
    assert res.returncode == 1
    assert "outside the stroke" in json.loads(res.stdout)["message"]
    res = run("ik", "0", "0", "1200", "0", "0", "0", "--geometry", str(DATA / "table1_as_printed.yaml"))
    assert res.returncode == 2 and "cannot be assembled" in res.stderr and "Traceback" not in res.stderr


def test_help_runs() -> None:
    res = subprocess.run([sys.executable, "-m", "hexapod_ros.cli", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "hexapod ik" in res.stdout
    assert Path(VENV_BIN / "kinematics_server").exists()


def test_the_command_table_is_what_the_modules_register() -> None:
    """Issue 39: app.COMMANDS (which module adds which subcommand, so that only that module is imported) against
    the parsers the modules add: the same names, each added by the module the table names."""
    import argparse
    import importlib

    from hexapod_ros.cli import app

    for module in set(app.COMMANDS.values()):
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"hexapod_ros.cli.{module}").register(sub)
        assert set(sub.choices) == {n for n, m in app.COMMANDS.items() if m == module}, module
    every = next(a for a in app.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(every.choices) == list(app.COMMANDS)


@pytest.mark.parametrize("argv, absent", [
    (["--help"], ("numpy", "yaml", "rclpy", "numba", "scipy", "matplotlib", "hexapod_ros.cli.kinematics")),
    (["ik", "0", "0", "1176.9", "0", "10", "0"], ("rclpy", "numba", "scipy", "matplotlib", "hexapod_ros.cli.cell")),
    (["fk", *["1397"] * 6], ("rclpy", "numba", "scipy", "matplotlib")),
    (["bogus"], ("numpy",)),
])
def test_a_subcommand_imports_only_what_it_needs(argv: list[str], absent: tuple[str, ...]) -> None:
    """Issue 39: `hexapod --help` imports no subcommand; ik no compiler, no ROS, no plotting (their imports are
    most of a slow start); the oracle is the interpreter's own list of imported modules after the command ran."""
    code = ("import sys, contextlib, io\n"
            "from hexapod_ros.cli.app import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            "    try:\n        rc = main(sys.argv[1:])\n    except SystemExit as e:\n        rc = e.code\n"
            "print(rc, ' '.join(sorted(sys.modules)))\n")
    res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=60)
    rc, loaded = res.stdout.split(" ", 1)
    assert rc in ("0", "2"), res.stdout[-500:] + res.stderr[-2000:]
    present = [m for m in absent if m in loaded.split()]
    assert not present, f"hexapod {' '.join(argv)} imported {present}"


def test_workspace_json_keys() -> None:
    res = run("workspace", "--tilt", "5", "--min-cell-mm", "25", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    lo, hi = out["volume_bounds_m3"]
    assert 0 < lo <= out["volume_m3"] <= hi
    assert len(out["sphere"]["center_mm"]) == 3 and out["sphere"]["radius_mm"] > 100
    assert {"center_mm", "radius_mm", "height_mm", "volume_m3"} <= set(out["cylinder"])
    assert out["singularity_free"] is True


def test_workspace_bad_tilt() -> None:
    for bad in ("nan", "-3", "75"):
        res = run("workspace", "--tilt", bad)
        assert res.returncode == 2 and "--tilt" in res.stderr and "Traceback" not in res.stderr


def test_workspace_sweep_and_plots(tmp_path: Path) -> None:
    res = run("workspace-sweep", "--tilt-max", "4", "--step", "2", "--min-cell-mm", "25", "--plot", str(tmp_path), "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    radii = [r["sphere"]["radius_mm"] for r in out["rows"]]
    assert len(radii) == 3 and radii[0] > radii[1] > radii[2]  # the sphere shrinks with tilt (paper Fig. 7)
    assert all(Path(f).stat().st_size > 10_000 for f in out["plots"])


@pytest.mark.node  # hexapod demo starts the cell
def test_demo_main_job_passes(tmp_path: Path) -> None:
    """`make demo` (hexapod demo) end to end, steps 1-4: nodes started, every answer checked, exit 0.
    Step 5, the campaign, is `hexapod campaign`, run end to end in test_campaign.py (once per suite)."""
    res = subprocess.run([str(VENV_BIN / "hexapod"), "demo", "--json", "--poses", "50", "--no-campaign"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["ok"] and out["stream"]["received"] == 50
    assert out["workspace"]["guard_forwarded"] == 6 and out["workspace"]["guard_stopped"]
    assert "campaign" not in out


def test_hostile_geometry_files_exit_2_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    """Issue 12 §2: `hexapod ik/fk --geometry FILE` on a bad file is bad input: exit 2, one line. Every file
    through the command's own entry point in this process (an exception escaping it is the traceback a user
    would see), and the first of them through the installed executable too (each run there is a 1.3 s start-up)."""
    import contextlib
    import io

    from hostile_files import write_hostile_geometries

    from hexapod_ros.cli.app import main

    jobs = [(name, cmd, path) for name, path in write_hostile_geometries(tmp_path / "hostile").items()
            for cmd in (("ik", "0", "0", "1176.9", "0", "0", "0"), ("fk", *["1397"] * 6))]
    for name, cmd, path in jobs:
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main([*cmd, "--geometry", str(path)])
        assert code == 2, (name, cmd[0], code, err.getvalue())
        assert len(err.getvalue().strip().splitlines()) == 1, (name, err.getvalue())
    for name, cmd, path in jobs[:2]:
        res = run(*cmd, "--geometry", str(path))
        assert res.returncode == 2, (name, cmd[0], res.returncode, res.stderr)
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, (name, res.stderr)


def _strict_json(text: str) -> object:
    def refuse(name: str) -> None:
        raise AssertionError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_numbers_at_the_edge_are_bad_input_or_null_never_infinity() -> None:
    """Issue 12 §9: a negative length is bad input (exit 2, naming it); a pose so far away that its
    lengths overflow is reported with nulls and "finite": false, in JSON every reader takes."""
    res = run("fk", "-1397", "1397", "1397", "1397", "1397", "1397")
    assert res.returncode == 2 and "L1=-1397" in res.stderr and "Traceback" not in res.stderr
    res = run("fk", "0", "1397", "1397", "1397", "1397", "1397", "--json")
    assert res.returncode == 2 and "L1=0" in _strict_json(res.stdout)["error"]  # type: ignore[index]
    res = run("ik", "0", "0", "1e300", "0", "0", "0", "--json")
    out = _strict_json(res.stdout)
    assert res.returncode == 0 and out["finite"] is False and out["reachable"] is False  # type: ignore[index]
    assert out["lengths_mm"] == [None] * 6  # type: ignore[index]
    res = run("fk", "2000", "1397", "1397", "1397", "1397", "1397", "--json")  # outside the stroke: no pose, exit 1
    out = _strict_json(res.stdout)
    assert res.returncode == 1 and out["success"] is False and out["residual_mm"] is None  # type: ignore[index]
