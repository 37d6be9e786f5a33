"""The ``uavdepth`` command line: one entry point, subcommands registered by each package.

Each module in :data:`COMMAND_MODULES` has ``register(subparsers)``, which adds
its subcommands with ``set_defaults(func=handler)``.  Modules keep heavy
imports inside their handlers so ``uavdepth --help`` stays fast.

A :class:`~flights.common.errors.UserError` from any handler is printed as
one line on stderr (no traceback) and exits with its code (2 by default);
Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flights.common.errors import UserError

# The packages' command modules, in the order their commands appear in --help.
COMMAND_MODULES = (
    "flights.commands",  # fly, replay, compare, demo, import
    "flights.evaluate",  # eval
    "flights.training",  # train
    "mission.cli",  # plan, mission
    "sim.cli",  # sim, render
    "perception.cli",  # models
    "flights.doctor",  # doctor
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavdepth",
        description="Plan, fly (real or simulated), record, replay and compare UAV depth perception.",
    )
    parser.add_argument("--version", action="version", version=f"uavdepth {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("uavdepth")
    except PackageNotFoundError:
        return "0+unknown"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return int(args.func(args) or 0)
    except UserError as err:
        print(f"uavdepth {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"uavdepth {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
