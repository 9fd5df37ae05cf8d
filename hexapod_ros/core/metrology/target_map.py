"""Which SA point is which cell target: the optional `target_map` file.

Without a map a cell target `leg_1_ball` is SA's point `<collection>;<group>;leg_1_ball` (the ingester's
`t2sa_collection`, default A, and `t2sa_group`, default HEXAPOD), and an exported row's target name is the
cell's name. A map names other SA points for some targets, one per line:

    # cell target      SA point (collection;group;target, group;target or target)
    nest_1             A;NESTS;N1
    leg_1_ball         LEG1_BALL

Separators: whitespace, ',' or '='. Comments start with '#' or '//'. The map applies to measurements on
request (T2SA) and to imported files and streamed points (a row whose SA point is in the map takes the
cell's name). Each cell target and each SA point appear once.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from hexapod_ros.core.config_file import read_bounded_text
from hexapod_ros.core.errors import ConfigurationError, MetrologyError
from hexapod_ros.core.metrology.t2sa import PointPath

MAX_BYTES = 2**20


@dataclass(frozen=True)
class TargetMap:
    collection: str = "A"
    group: str = "HEXAPOD"
    to_sa: dict[str, PointPath] = field(default_factory=dict)  # cell target -> SA point

    def sa_point(self, target: str) -> PointPath:
        return self.to_sa.get(target) or PointPath(self.collection, self.group, target)

    def cell_name(self, sa_collection: str | None, sa_group: str | None, sa_target: str) -> str:
        """The cell's name of an SA point (an exported row): the mapped target, else SA's target name."""
        for cell, p in self.to_sa.items():
            if p.target == sa_target and (sa_group is None or p.group == sa_group) and (
                    sa_collection is None or p.collection == sa_collection):
                return cell
        return sa_target


def parse_target_map(text: str, source: str = "target map", collection: str = "A", group: str = "HEXAPOD"
                     ) -> TargetMap:
    """ConfigurationError naming the line on a malformed or repeated entry."""
    out: dict[str, PointPath] = {}
    seen: dict[str, int] = {}
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#") or line.startswith("//"):
            continue
        parts = [p for p in re.split(r"[\s,=]+", line) if p]
        if len(parts) != 2:
            raise ConfigurationError(f"{source} line {no}: expected '<cell target> <SA point>', got {line!r}")
        cell, sa = parts
        try:
            path = PointPath.parse(sa, collection, group)
        except MetrologyError as exc:
            raise ConfigurationError(f"{source} line {no}: {exc}") from None
        if cell in out:
            raise ConfigurationError(f"{source} line {no}: target '{cell}' mapped twice")
        if path.text() in seen:
            raise ConfigurationError(f"{source} line {no}: SA point '{path.text()}' already mapped on line "
                                     f"{seen[path.text()]}")
        out[cell], seen[path.text()] = path, no
    return TargetMap(collection, group, out)


def load_target_map(path: str | Path | None, collection: str = "A", group: str = "HEXAPOD") -> TargetMap:
    """The map of the file at `path`, or the identity map (path None or '')."""
    if not path:
        return TargetMap(collection, group)
    text = read_bounded_text(Path(path), MAX_BYTES, "target map", ConfigurationError,
                             "a target map is a text file of '<cell target> <SA point>' lines")
    return parse_target_map(text, str(path), collection, group)
