"""docs/nodes.md's parameter tables, written from the nodes' ParamTables (core.parameters): `python tools/param_docs.py`
rewrites each block between `<!-- parameters: NODE -->` and `<!-- /parameters -->`; `--check` exits 1 naming the
blocks that differ (test/test_parameters.py runs the same comparison)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

from hexapod_ros.core.console.settings import CONSOLE_TABLE
from hexapod_ros.core.parameters import ParamTable
from hexapod_ros.nodes.driver_tables import LINUXCNC_TABLE, SIM_TABLE
from hexapod_ros.nodes.tables import (
    CALIBRATION_TABLE,
    GUARD_TABLE,
    KINEMATICS_TABLE,
    PLANNER_TABLE,
    RECORDER_TABLE,
    TRACKER_TABLE,
)

DOC = Path(__file__).resolve().parent.parent / "docs" / "nodes.md"
TABLES: dict[str, ParamTable] = {t.node: t for t in (SIM_TABLE, LINUXCNC_TABLE, KINEMATICS_TABLE, GUARD_TABLE,
                                                     PLANNER_TABLE, RECORDER_TABLE, CONSOLE_TABLE, TRACKER_TABLE,
                                                     CALIBRATION_TABLE)}
BLOCK = re.compile(r"(<!-- parameters: (\S+) -->\n)(.*?)(<!-- /parameters -->)", re.S)


def rendered(text: str) -> str:
    """`text` with every parameter block written from its table."""
    def one(m: re.Match[str]) -> str:
        table = TABLES.get(m.group(2))
        if table is None:
            raise SystemExit(f"docs/nodes.md: no parameter table for node {m.group(2)!r}")
        return m.group(1) + table.markdown() + m.group(4)
    return BLOCK.sub(one, text)


def main(argv: list[str]) -> int:
    text = DOC.read_text()
    found = {m.group(2) for m in BLOCK.finditer(text)}
    missing = sorted(set(TABLES) - found)
    new = rendered(text)
    if "--check" in argv:
        stale = sorted(m.group(2) for m in BLOCK.finditer(text) if m.group(3) != TABLES[m.group(2)].markdown())
        if stale or missing:
            print(f"docs/nodes.md: parameter tables out of date: {', '.join(stale) or '-'}; missing: "
                  f"{', '.join(missing) or '-'} (python tools/param_docs.py writes them)")
            return 1
        return 0
    if missing:
        print(f"docs/nodes.md: add a block for {', '.join(missing)}: <!-- parameters: NODE --> <!-- /parameters -->")
        return 1
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
