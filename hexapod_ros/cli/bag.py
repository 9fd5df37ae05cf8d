"""`hexapod bag-recover`: a bag cut short or damaged rebuilt from its whole chunks.

Exit status: 0 messages recovered, 1 nothing recovered, 2 no bag.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hexapod_ros import json_out
from hexapod_ros.cli.common import CliError
from hexapod_ros.core.errors import BagError


def register(sub: Any) -> None:
    rec = sub.add_parser("bag-recover", help="rebuild a bag cut short by a crash (no metadata.yaml) into DIR-recovered")
    rec.add_argument("bag", help="bag directory (bags/<run-id>)")
    rec.add_argument("--json", action="store_true", help="print the result as JSON")
    rec.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from hexapod_ros.bag.store import recover

    try:
        out_dir, n, reports = recover(Path(args.bag))
    except BagError as exc:
        raise CliError(str(exc)) from None
    res = {"recovered_bag": str(out_dir), "messages": n,
           "damaged": any(r.damaged for r in reports),
           "files": [{"file": r.file, "chunks_read": r.chunks_read,
                      "skipped": [{"offset": k.offset, "reason": k.reason} for k in r.skipped],
                      "torn_tail_bytes": r.torn_tail_bytes, "chunks_without_crc": r.chunks_without_crc}
                     for r in reports]}
    if args.json:
        print(json_out.dumps(res))
    else:
        print(f"recovered {n} messages into {out_dir}")
        for r in reports:
            print(f"  {r.describe()}")
    return 0 if n > 0 else 1  # nothing recovered is a failure
