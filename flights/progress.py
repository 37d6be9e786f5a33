"""Progress bars of the long commands (replay, compare, eval): rich, or nothing when progress is off."""

from __future__ import annotations


class ProgressBar:
    """``advance()`` once per item, ``close()`` at the end (or use it as a context manager).

    ``stderr=True`` draws on stderr and clears the bar when done, for commands whose stdout is
    a result (eval's table and JSON line); otherwise the finished bar stays on stdout.
    """

    def __init__(self, enabled: bool, total: int, label: str, stderr: bool = False):
        self._p = None
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            cols = (TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
            console = Console(stderr=True) if stderr else None
            self._p = Progress(*cols, console=console, transient=stderr)
            self._task = self._p.add_task(label, total=total or None)
            self._p.start()

    def advance(self) -> None:
        if self._p is not None:
            self._p.advance(self._task)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()
            self._p = None

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
