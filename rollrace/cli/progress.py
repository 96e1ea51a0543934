"""Progress of the long commands on stderr (stdout keeps the results, --json stays parseable).

In a terminal a rich bar with the count, elapsed time and ETA; elsewhere (a pipe, a log file, CI)
one plain line per step, so a user who redirects the output still sees the command is alive:

    roll ON: lap 3/10 7.99 s | 3/20 laps, 0:00:12 elapsed, ETA 0:00:28

quiet=True (the commands' --json) prints nothing at all.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

_LapCallback = Callable[[object], None]


def _hms(seconds: float) -> str:
    s = max(0, int(round(seconds)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """`total` steps of `unit` (laps, runs, benchmarks); None when the total is not known (no ETA).
    tty: force the bar (True) or plain lines (False; no refresh thread), default: the stream's.
    eta=False: steps too unlike for a mean pace to say anything (benchmarks).

    note(text): a status line (a new run starts); step(text): one step done. Use as a context
    manager so that the terminal bar is closed however the command ends."""

    def __init__(self, what: str, total: int | None, unit: str = "laps", quiet: bool = False,
                 stream: TextIO | None = None, tty: bool | None = None, eta: bool = True) -> None:
        self.what, self.total, self.unit, self.quiet, self.show_eta = what, total, unit, quiet, eta
        self.stream = stream or sys.stderr
        self.done = 0
        self.t0 = time.monotonic()
        self._last_line = -1e9
        self._bar = self._task = None
        is_tty = self.stream.isatty() if tty is None else tty
        if not quiet and is_tty:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn(f"[bold]{what}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
                                     TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                     TextColumn("{task.description}"), console=Console(file=self.stream),
                                     transient=True)
            self._task = self._bar.add_task("", total=total)

    def __enter__(self) -> "Progress":
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def eta(self) -> float | None:
        """Seconds left at the mean pace so far; None before the first step or without a total."""
        if not self.total or not self.done or not self.show_eta:
            return None
        return self.elapsed() / self.done * max(0, self.total - self.done)

    def _line(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()
        self._last_line = time.monotonic()

    def note(self, text: str) -> None:
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(self._task, description=text)
            self._bar.console.print(text, highlight=False)
        else:
            self._line(f"{self.what}: {text}")

    def step(self, text: str = "", n: int = 1) -> None:
        self.done += n
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(self._task, advance=n, description=text)
            return
        done = round(self.done)  # set() may report a fraction of a step
        count = f"{done}/{self.total}" if self.total else f"{done}"
        eta = self.eta()
        tail = f"{count} {self.unit}, {_hms(self.elapsed())} elapsed"
        tail += f", ETA {_hms(eta)}" if eta is not None else ""
        self._line(f"{self.what}: {text} | {tail}" if text else f"{self.what}: {tail}")

    def set(self, done: float, text: str = "", every_s: float = 2.0) -> None:
        """Progress as a level (a solver's fraction of its work, scaled to `total`) that may be
        reported many times a second: the bar follows each call, plain lines come at most every
        `every_s` seconds (and at the end)."""
        self.done = done
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=done, description=text)
            return
        if time.monotonic() - self._last_line >= every_s or (self.total and done >= self.total):
            self.step(text, n=0)

    def on_lap(self, run: str, laps: int, per_run: bool = False) -> _LapCallback:
        """A run loop's on_lap callback for one run of `laps` timed laps: a step per timed lap
        (out-laps, numbered 0, are noted without counting); per_run: the steps are runs, so
        only the run's last lap counts and the others are noted."""

        def cb(lap) -> None:
            n = int(getattr(lap, "lap", 0))
            t = getattr(lap, "time_s", None)
            took = f" {t:.2f} s" if isinstance(t, (int, float)) else ""
            if n <= 0:
                self.note(f"{run}: out-lap done{took}")
            elif per_run and n < laps:
                self.note(f"{run}: lap {n}/{laps}{took}")
            else:
                self.step(f"{run}: lap {n}/{laps}{took}")

        return cb

