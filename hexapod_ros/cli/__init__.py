"""The `hexapod` command (console script `hexapod = hexapod_ros.cli:main`): one module per group of
subcommands, each adding its parsers with a `run(args) -> exit status`; `app` dispatches."""

from __future__ import annotations

from hexapod_ros.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
