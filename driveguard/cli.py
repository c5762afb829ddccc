"""The `driveguard` command: attacks, restoration models, training and evaluation."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from simdata import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="driveguard",
        description="Restore attacked camera frames with the DriveGuard autoencoders. "
        "Training and evaluation are not built yet; see README.md, 'Status'.",
    )
    parser.add_argument("--version", action="version", version=f"driveguard {__version__}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
