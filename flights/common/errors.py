"""The one exception type for mistakes a user can make (bad file, bad URL, missing device).

Code anywhere in uavdepth raises :class:`UserError` with a message that names
the file/field/URL and says what to do.  The CLI prints the message alone —
no traceback — and exits with ``exit_code`` (2 unless a command says otherwise).

:class:`Terminated` is how SIGTERM (what systemd, docker and ``kill`` send)
arrives: a ``KeyboardInterrupt``, so every path that ends cleanly on Ctrl-C —
closing the record, stopping the sim, keeping a resumable partial — does the
same on SIGTERM, and the CLI exits 143 (128 + 15) instead of 130.
"""


class UserError(Exception):
    """An error the user can fix; ``str(err)`` is the whole message."""

    exit_code = 2

    def __init__(self, message: str, exit_code: int | None = None):
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt (see :func:`flights.cli.main`)."""

    exit_code = 143
