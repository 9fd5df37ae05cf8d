"""Where the package's data files (config/) are, installed or in a source checkout."""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "hexapod_ros"


def config_dir() -> Path:
    """The directory holding the package's config YAML files.

    Order: $HEXAPOD_CONFIG_DIR; the source checkout next to this module (editable installs);
    the ament share directory (colcon install or a real ROS install); <sys.prefix>/share.
    """
    env = os.environ.get("HEXAPOD_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent.parent / "config"
    if (here / "moog_5000e.yaml").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory(PACKAGE)) / "config"
        if share.is_dir():
            return share
    except (ImportError, LookupError, ValueError):  # no ament index, or package not registered
        pass
    return Path(sys.prefix) / "share" / PACKAGE / "config"


def default_geometry_file() -> Path:
    """The nominal MOOG FCS 5000E geometry file (Table 1, B1/B6 corrected)."""
    return config_dir() / "moog_5000e.yaml"


def geometry_path(path: str | Path | None) -> Path:
    """The geometry file a parameter or option names; empty or None: the nominal MOOG FCS 5000E."""
    return Path(path) if path else default_geometry_file()
