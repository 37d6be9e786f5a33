"""What a failing record write says: the OS reason inside foxglove's errors, told once.

When the disk fills (or goes read-only), foxglove-sdk's MCAP sink fails on
every message logged after that, and logs a warning for each one
(``error logging message: McapError(...)``, through Python's ``logging`` as
``foxglove.log_sink_set``).  The writer finds the same failure at its next
chunk flush and reports it once, naming the file and the free space; the
sink's per-message warnings would only bury that one line, so they are kept
off the terminal.  Warnings from other sinks (the live view's) still show.
"""

from __future__ import annotations

import logging

FOXGLOVE_SINK_LOGGER = "foxglove.log_sink_set"
OS_REASONS = ("No space left on device", "Read-only file system", "Input/output error", "Disk quota exceeded")


def io_reason(exc: BaseException | None) -> str:
    """The reason worth showing: foxglove's MCAP errors name the OS error deep inside their text."""
    text = str(exc)
    for reason in OS_REASONS:
        if reason in text:
            return reason
    return text or type(exc).__name__


def _not_an_mcap_write_failure(record: logging.LogRecord) -> bool:
    return not record.getMessage().startswith("error logging message: McapError")


def quiet_mcap_sink_warnings() -> None:
    """Keep foxglove's per-message MCAP failure warnings off the terminal (idempotent)."""
    logger = logging.getLogger(FOXGLOVE_SINK_LOGGER)
    if _not_an_mcap_write_failure not in logger.filters:
        logger.addFilter(_not_an_mcap_write_failure)
