"""The ``uavdepth`` subcommands of the mission package (none yet)."""


def register(subparsers) -> None:
    """Add this package's subcommands to the ``uavdepth`` parser."""
