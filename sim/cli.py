"""The ``uavdepth`` subcommands of the sim package (none yet)."""


def register(subparsers) -> None:
    """Add this package's subcommands to the ``uavdepth`` parser."""
