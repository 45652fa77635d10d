"""Progress of a run: images done / failed / remaining, per stage.

Flows report each finished (image, stage) to :class:`RunProgress`; listeners
(the CLI's live display) subscribe with :func:`add_listener`. Kept out of the
flow parameters so deployments stay JSON-only.
"""

from __future__ import annotations

from typing import Callable, Iterable

__all__ = ["RunProgress", "add_listener", "remove_listener"]

_LISTENERS: list[Callable[["RunProgress"], None]] = []


def add_listener(fn: Callable[["RunProgress"], None]) -> None:
    """Call ``fn(progress)`` after every update of any run in this process."""
    _LISTENERS.append(fn)


def remove_listener(fn: Callable[["RunProgress"], None]) -> None:
    if fn in _LISTENERS:
        _LISTENERS.remove(fn)


class RunProgress:
    """Counts of (image, stage) outcomes of one run.

    Parameters
    ----------
    run_id : str
    stages : iterable of str
        Stage names in pipeline order.
    n_images : int
    """

    def __init__(self, run_id: str, stages: Iterable[str], n_images: int) -> None:
        self.run_id = run_id
        self.stages = list(stages)
        self.n_images = int(n_images)
        self.counts = {s: {"ok": 0, "reused": 0, "failed": 0, "skipped": 0} for s in self.stages}
        self.finished = False
        self._notify()

    def update(self, stage: str, status: str, computed: bool = True) -> None:
        """Record one outcome (``status`` ok / failed / skipped)."""
        c = self.counts[stage]
        if status == "ok":
            c["ok" if computed else "reused"] += 1
        else:
            c[status if status in c else "failed"] += 1
        self._notify()

    def finish(self) -> None:
        self.finished = True
        self._notify()

    def done(self, stage: str) -> int:
        c = self.counts[stage]
        return c["ok"] + c["reused"]

    def remaining(self, stage: str) -> int:
        c = self.counts[stage]
        return self.n_images - sum(c.values())

    def rows(self) -> list[tuple[str, int, int, int, int]]:
        """``(stage, done, failed+skipped, remaining, reused)`` per stage."""
        return [(s, self.done(s), self.counts[s]["failed"] + self.counts[s]["skipped"],
                 self.remaining(s), self.counts[s]["reused"]) for s in self.stages]

    def line(self) -> str:
        """One line, e.g. ``preprocess 3/5 (1 failed)  layout 2/5``."""
        parts = []
        for s, done, bad, rem, _ in self.rows():
            parts.append(f"{s} {done}/{self.n_images}" + (f" ({bad} failed)" if bad else ""))
        return "  ".join(parts)

    def _notify(self) -> None:
        for fn in list(_LISTENERS):
            try:
                fn(self)
            except Exception:  # noqa: BLE001 - a display must never break a run
                pass
