"""One progress view of a batch: flights done / running / failed, the ETA and each running flight's phase.

On a terminal it is a rich live table redrawn twice a second; in a log (no
terminal) each finished flight is one line, so CI logs and ``nohup`` files
stay readable.
"""

from __future__ import annotations

import time


class BatchView:
    def __init__(self, sweep, todo: list, where: str, live: bool = True):
        self.total, self.where, self.live = len(todo), where, live
        self.names = {j.key: j.name for j in todo}
        self.skipped = len(sweep.jobs) - len(todo)
        self.done = self.failed = 0
        self.phases: dict = {}
        self.t0 = time.monotonic()
        self._live = None

    def __enter__(self):
        print(f"batch: {self.total} flight(s) to fly on {self.where}"
              + (f" ({self.skipped} complete before, kept)" if self.skipped else ""), flush=True)  # fmt: skip
        if self.live:
            from rich.live import Live

            self._live = Live(self._render(), refresh_per_second=2, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc):
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(*exc)

    def finished(self, result) -> None:
        if result.status == "complete":
            self.done += 1
        else:
            self.failed += 1
        self.phases.pop(result.key, None)
        if self._live is None:
            extra = f" on node {result.node_id[:8]}" if result.node_id else ""
            wall = f" in {result.wall_s:.0f} s" if result.wall_s else ""
            why = f": {result.error}" if result.error else ""
            print(
                f"[{self.done + self.failed}/{self.total}] {result.name}: {result.status}{extra}{wall}{why}", flush=True
            )

    def update(self, phases: dict) -> None:
        self.phases = {k: v for k, v in phases.items() if v[0] not in ("complete",) and not v[0].startswith("failed")}
        if self._live is not None:
            self._live.update(self._render())

    def eta_s(self) -> float | None:
        finished = self.done + self.failed
        if not finished:
            return None
        return (time.monotonic() - self.t0) / finished * (self.total - finished)

    def _render(self):
        from rich.table import Table

        eta = self.eta_s()
        running = len(self.phases)
        title = (f"flights: {self.done} done · {running} running · {self.failed} failed · "
                 f"{self.total - self.done - self.failed - running} queued · ETA "
                 f"{'–' if eta is None else f'{eta / 60:.1f} min'}")  # fmt: skip
        table = Table(title=title, title_justify="left")
        for col in ("flight", "node", "phase", "for"):
            table.add_column(col)
        now = time.time()
        for key, (phase, node, since) in sorted(self.phases.items()):
            table.add_row(self.names.get(key, key), node, phase, f"{now - since:.0f} s")
        return table
