"""Progress lines with an ETA for the long commands (tune, sweep, report, compare), and time budgets.

:class:`Progress` is called with the number of finished items; it writes one line, at most every
``every`` seconds and always at the end, through ``say`` (the CLI's stderr line):

    [hybridgen] ur10_ball: round 1: 35/50 runs (70 %), 12 s elapsed, ETA 5 s

:class:`Budget` is a wall-clock budget: ``expired`` says when it is spent, ``check`` raises
:class:`hybridgen.errors.BudgetError` (a ``TimeoutError``) naming what was running.
numpy-free, CasADi-free: the runtime-side layers use it.
"""

from __future__ import annotations

import time

from hybridgen.errors import BudgetError

__all__ = ["Progress", "Budget", "format_seconds"]


def format_seconds(s: float) -> str:
    """``"42 s"``, ``"3 min 5 s"``, ``"1 h 2 min"``."""
    s = max(0.0, float(s))
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60)} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60)} min"


class Progress:
    """A progress line with an ETA (linear in the items done), through ``say``.

    Parameters
    ----------
    label : str
        What runs (``"ur5_table: sweep"``).
    total : int
        Number of items.
    say : callable or None
        Where the line goes (None: nowhere).
    unit : str
        Name of the items (``"runs"``).
    every : float
        Least seconds between two lines (the last line always goes out).
    clock : callable
        The clock (seconds), for tests.
    """

    def __init__(self, label: str, total: int, say=None, *, unit: str = "runs", every: float = 2.0,
                 clock=time.monotonic):
        self.label, self.total, self.say, self.unit, self.every, self.clock = label, int(total), say, unit, every, clock
        self.start = clock()
        self._last = None
        self.lines = 0

    def line(self, done: int) -> str:
        """The progress line after ``done`` items."""
        elapsed = self.clock() - self.start
        pct = 100.0 * done / self.total if self.total else 100.0
        text = f"{self.label}: {done}/{self.total} {self.unit} ({pct:.0f} %), {format_seconds(elapsed)} elapsed"
        if 0 < done < self.total:
            text += f", ETA {format_seconds(elapsed / done * (self.total - done))}"
        return text

    def __call__(self, done: int, total: int | None = None) -> None:
        """Report ``done`` finished items (a line at most every ``every`` s, and at the end); ``total``
        (as a :class:`hybridgen.study.jobs.Runner` passes it) is ignored: the total is the label's."""
        now = self.clock()
        if self.say is None:
            return
        if done >= self.total or self._last is None or now - self._last >= self.every:
            self._last = now
            self.lines += 1
            self.say(self.line(done))


class Budget:
    """A wall-clock budget of ``seconds`` from its creation (None or inf: unlimited).

    Parameters
    ----------
    seconds : float or None
        The budget.
    clock : callable
        The clock (seconds), for tests.
    """

    def __init__(self, seconds: float | None, clock=time.monotonic):
        self.seconds = float("inf") if seconds is None else float(seconds)
        self.clock = clock
        self.start = clock()

    @property
    def elapsed(self) -> float:
        """Seconds since the start."""
        return self.clock() - self.start

    @property
    def remaining(self) -> float:
        """Seconds left (negative when overspent)."""
        return self.seconds - self.elapsed

    @property
    def expired(self) -> bool:
        """Whether the budget is spent."""
        return self.remaining <= 0

    def check(self, what: str) -> None:
        """Raise :class:`~hybridgen.errors.BudgetError` naming ``what`` when the budget is spent."""
        if self.expired:
            raise BudgetError(f"the time budget of {format_seconds(self.seconds)} is spent ({what}, after "
                              f"{format_seconds(self.elapsed)})")
