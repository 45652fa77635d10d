"""Live progress of a run in the terminal: images done / failed / remaining, per stage."""

from __future__ import annotations

import contextlib
import sys
import time

from .progress import RunProgress, add_listener, remove_listener

__all__ = ["live_progress"]


def _table(p: RunProgress):
    from rich.table import Table

    t = Table(title=f"run {p.run_id}: {p.n_images} images", title_justify="left")
    for col in ("stage", "done", "reused", "failed/skipped", "remaining"):
        t.add_column(col, justify="left" if col == "stage" else "right")
    for stage, done, bad, rem, reused in p.rows():
        t.add_row(stage, str(done), str(reused), str(bad), str(rem))
    return t


@contextlib.contextmanager
def live_progress(echo=print, *, interval: float = 2.0):
    """Show the progress of runs started inside the block.

    On a terminal: a live ``rich`` table. Otherwise one line per change, at
    most every ``interval`` seconds (and the final counts).
    """
    if sys.stderr.isatty():
        from rich.console import Console
        from rich.live import Live

        live = Live(console=Console(stderr=True), refresh_per_second=4, transient=False)
        live.start()

        def show(p: RunProgress) -> None:
            live.update(_table(p))

        add_listener(show)
        try:
            yield
        finally:
            remove_listener(show)
            live.stop()
        return
    last = [0.0, ""]

    def show_line(p: RunProgress) -> None:
        line = p.line()
        now = time.monotonic()
        if line != last[1] and (p.finished or now - last[0] >= interval):
            echo(f"[{p.run_id}] {line}")
            last[0], last[1] = now, line

    add_listener(show_line)
    try:
        yield
    finally:
        remove_listener(show_line)
