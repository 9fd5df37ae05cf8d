"""Rewrite the build machine's include paths baked into the ROS 2 wheels' CMake exports.

The ros-jazzy-* wheels were built under /opt/python/cpXY-cpXY; their exported CMake files name
that interpreter's include dir and numpy's include dir. Configure fails until those strings under
<venv>/share are replaced by this interpreter's include dir and numpy's. Idempotent: a second run
finds nothing to rewrite. Run with the venv's python.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

FOREIGN_PREFIX = re.compile(r"/opt/python/cp3\d+-cp3\d+")


def rewrite(share: Path) -> int:
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    numpy_pat = re.compile(FOREIGN_PREFIX.pattern + r"/lib/python3\.\d+/site-packages/numpy/_core/include")
    py_pat = re.compile(FOREIGN_PREFIX.pattern + r"/include/python3\.\d+")
    changed = 0
    for path in share.rglob("*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        if "/opt/python/" not in text:
            continue
        new = numpy_pat.sub(np_include, text)
        new = py_pat.sub(py_include, new)
        if new != text:
            path.write_text(new, encoding="utf-8", errors="surrogateescape")
            changed += 1
    return changed


def main() -> int:
    share = Path(sys.prefix) / "share"
    n = rewrite(share)
    print(f"fix_wheel_cmake: {n} CMake file(s) rewritten under {share}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
