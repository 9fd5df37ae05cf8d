"""`python -m hexapod_ros.cli`."""

from __future__ import annotations

from hexapod_ros.cli.app import main

raise SystemExit(main())
