"""The one exception type for mistakes a user can make (bad file, bad URL, missing device).

Code anywhere in uavdepth raises :class:`UserError` with a message that names
the file/field/URL and says what to do.  The CLI prints the message alone —
no traceback — and exits with ``exit_code`` (2 unless a command says otherwise).
"""


class UserError(Exception):
    """An error the user can fix; ``str(err)`` is the whole message."""

    exit_code = 2

    def __init__(self, message: str, exit_code: int | None = None):
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code
