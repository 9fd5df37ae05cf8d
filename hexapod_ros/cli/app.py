"""The `hexapod` command: offline and batch work at the human edge (mm and degrees, labelled).

  hexapod ik X Y Z PHI THETA SIGMA      pose in mm and T&T degrees -> leg lengths (mm)
  hexapod fk L1 L2 L3 L4 L5 L6          leg lengths in mm -> pose (mm, T&T degrees)
  hexapod workspace --tilt DEG          maximum tilt workspace: certified volume bounds, inscribed sphere
                                        and cylinder, singularity certificate [--torsion-free] [--plot DIR]
  hexapod workspace-sweep               the same for tilts 0..--tilt-max by --step (paper Fig. 7 and 9)
  hexapod cell                          the simulated cell's nodes, like a launch file (Ctrl-C stops all)
  hexapod campaign                      the calibration campaign on the simulated cell, recorded to bags/<run-id>
  hexapod calibrate BAG                 offline calibration of a campaign bag: calibrated geometry and report
  hexapod accuracy BAG --model FILE     commanded against measured poses of a bag, in a calibrated model's frames
  hexapod performance BAG.. --model F   the ISO 9283 pose test of bags: AP, RP, drift [--report DIR]
  hexapod bag-recover BAG               a bag cut short or damaged, rebuilt from its whole chunks
  hexapod controller-config linuxcnc    a LinuxCNC machine configuration written from a (calibrated) model
  hexapod demo                          the main job: kinematics over DDS, workspace, guard, campaign, calibration
  hexapod tracker-emulator              a T2SA server or stream adapter on the simulated cell (tests, rehearsal)
  hexapod tracker-import FILE           an operator's tracker export into the running cell

Every subcommand that reports numbers takes --json; those that compute on a geometry take
--geometry FILE (default: nominal MOOG FCS 5000E). Exit status: 0 done, 1 the job failed (no FK
solution, a failed campaign step, nothing recovered), 2 bad input, 3 a partial result (a damaged bag).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence
from typing import Any

from hexapod_ros import json_out
from hexapod_ros.core.errors import CellError, HexapodError

#: every subcommand and the module of hexapod_ros.cli that adds its parser (`register(sub)`, each subcommand with
#: `run(args) -> exit status` as its default). A module is imported only when one of its subcommands runs: `hexapod
#: --help` imports none (numpy, rclpy and the rest are for the commands that use them); test_cli checks this table
#: against what the modules register.
COMMANDS: dict[str, str] = {
    "ik": "kinematics", "fk": "kinematics",
    "workspace": "workspace", "workspace-sweep": "workspace",
    "cell": "cell", "campaign": "campaign",
    "calibrate": "calibrate", "accuracy": "calibrate",
    "performance": "performance", "bag-recover": "bag", "controller-config": "controller", "demo": "demo",
    "tracker-emulator": "tracker", "tracker-import": "tracker",
}


class _Parser(argparse.ArgumentParser):
    """argparse that takes a negative number in any notation as a value: `hexapod ik -1e-3 0 1176.9 0 0 0`
    (argparse's own rule knows only -1 and -1.5, so -1e-3 would be read as an option)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def command_in(argv: Sequence[str]) -> str | None:
    """The subcommand an argument list names: its first argument that is not an option (the command has no
    options of its own before the subcommand but -h), or None."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in COMMANDS else None


def build_parser(command: str | None = None, *, every: bool = True) -> argparse.ArgumentParser:
    """The parser with every subcommand's arguments (every=True), or with those of `command` only and the other
    subcommands by name (every=False: the modules of the others stay unimported)."""
    parser = _Parser(prog="hexapod", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="one of: " + ", ".join(COMMANDS) + " (above; `hexapod COMMAND --help`)")
    wanted = set(COMMANDS.values()) if every else {COMMANDS[command]} if command in COMMANDS else set()
    for name, module in COMMANDS.items():
        if name in sub.choices:
            continue  # added by its module with an earlier name
        if module in wanted:
            importlib.import_module(f"hexapod_ros.cli.{module}").register(sub)
        else:
            sub.add_parser(name, add_help=False)  # by name only: this run does not parse its arguments
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(command_in(argv), every=False).parse_args(argv)
    try:
        return int(args.run(args))
    except HexapodError as exc:  # CliError and every refusal of the core: bad input; the cell's failures: 1
        if getattr(args, "json", False):
            print(json_out.dumps({"error": str(exc)}))
        else:
            print(f"hexapod {args.command}: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, CellError) else 2


if __name__ == "__main__":
    raise SystemExit(main())
