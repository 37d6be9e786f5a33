"""The ``uavdepth`` command line: one entry point, subcommands registered by each package.

Each module in :data:`COMMAND_MODULES` has ``register(subparsers)``, which adds
its subcommands with ``set_defaults(func=handler)``.  Modules keep heavy
imports inside their handlers so ``uavdepth --help`` stays fast.

A :class:`~flights.common.errors.UserError` from any handler is printed as
one line on stderr (no traceback) and exits with its code (2 by default);
Ctrl-C exits 130, SIGTERM (handled the same way, see
:class:`~flights.common.errors.Terminated`) 143.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from flights.common.errors import Terminated, UserError

# The packages' command modules, in the order their commands appear in --help.
COMMAND_MODULES = (
    "flights.commands",  # fly, replay, compare, demo, import
    "flights.evaluate",  # eval
    "flights.training",  # train
    "flights.fleet.cli",  # batch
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


def raise_terminated(signum, frame):
    """SIGTERM handler: unwind like Ctrl-C does, so records are closed and children stopped."""
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    previous = signal.signal(signal.SIGTERM, raise_terminated) if threading_is_main() else None
    try:
        return _run(argv)
    finally:
        if previous is not None:  # main() called in-process (tests): leave the caller's handler as it was
            signal.signal(signal.SIGTERM, previous)


def _run(argv: list[str] | None) -> int:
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
    except BrokenPipeError:
        # `uavdepth spec | head -1`: the reader has gone, which is not an error of ours.  Point stdout at
        # /dev/null so the interpreter's final flush does not print a second traceback, and exit like
        # a process killed by SIGPIPE would (128 + 13).
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt as exc:
        terminated = isinstance(exc, Terminated)
        print(f"uavdepth {args.command}: {'terminated (SIGTERM)' if terminated else 'interrupted'}", file=sys.stderr)
        return Terminated.exit_code if terminated else 130


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
