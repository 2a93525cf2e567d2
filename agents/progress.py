"""Progress of a long command (``compare``, ``train``, ``verify``, ``python -m benchmarks``):
what is done of how much, at what rate, and how long is left.

One :class:`Progress` per command. On a terminal it draws a tqdm bar; otherwise (a log file,
CI) it prints lines: one per finished piece of work (:meth:`Progress.finished`), a heartbeat
every ``heartbeat_s`` seconds so that a long run never looks stuck, and a last line with the
total time (:meth:`Progress.close`). Every line carries the same figures,
:func:`figures`: ``done/total unit (pct), rate unit/s, ETA``.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any

#: Seconds between heartbeat lines off a terminal.
HEARTBEAT_S = 30.0


def print_line(text: str) -> None:
    """Print a status line to stdout at once (the default ``emit`` off a terminal).

    :param text: the line.
    """
    print(text, flush=True)


def duration(seconds: float) -> str:
    """A duration for a person: ``"42 s"``, ``"3 min 05 s"``, ``"2 h 07 min"``.

    :param seconds: the duration, >= 0.
    """
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def figures(done: float, total: float, elapsed: float, unit: str, initial: float = 0.0) -> str:
    """``1,234/10,000 steps (12%), 850 steps/s, ETA 10 min 20 s``.

    The rate is the mean since the start; the ETA is the rest at that rate ("ETA ?" before
    anything is done).

    :param done: work done.
    :param total: all the work (> 0).
    :param elapsed: seconds since the start.
    :param unit: the unit's plural, e.g. ``"steps"``.
    :param initial: work that was done before the start (a resumed run), not in the rate.
    """
    pct = 100.0 * done / total if total > 0 else 100.0
    rate = (done - initial) / elapsed if elapsed > 0 else 0.0
    eta = duration((total - done) / rate) if rate > 0 else "?"
    per_s = f"{rate:,.0f}" if rate >= 10 else f"{rate:.2g}"
    return f"{done:,.0f}/{total:,.0f} {unit} ({pct:.0f}%), {per_s} {unit}/s, ETA {eta}"


class Progress:
    """done/total of one command, as a tqdm bar on a terminal or as lines elsewhere.

    Thread-safe: a backend's progress thread may call :meth:`update_to` while the main thread
    calls :meth:`finished`.

    :param label: the command, e.g. ``"compare"`` (lines start with ``[label]``).
    :param total: all the work, in ``unit``.
    :param unit: the unit's plural (``"steps"``, ``"episodes"``, ``"benchmarks"``).
    :param terminal: draw a bar (None: when stdout is a terminal).
    :param emit: receives the lines off a terminal.
    :param heartbeat_s: seconds between heartbeats off a terminal (0: none).
    :param detail: extra text for each heartbeat (e.g. a per-arm breakdown), or None.
    :param enabled: False: show and print nothing.
    :param clock: the time source (seconds).
    :param initial: work done before the start (a resumed run): counted done, not in the rate.
    """

    def __init__(
        self,
        label: str,
        total: float,
        unit: str,
        *,
        terminal: bool | None = None,
        emit: Callable[[str], None] = print_line,
        heartbeat_s: float = HEARTBEAT_S,
        detail: Callable[[], str] | None = None,
        enabled: bool = True,
        clock: Callable[[], float] = time.monotonic,
        initial: float = 0.0,
    ) -> None:
        self.label, self.total, self.unit = label, float(total), unit
        self.done = self.initial = float(initial)
        self._emit, self._detail, self._clock = emit, detail, clock
        self._start = clock()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bar: Any = None
        self._thread: threading.Thread | None = None
        self.enabled = enabled
        if not enabled:
            return
        if terminal if terminal is not None else sys.stdout.isatty():
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, initial=initial, unit=unit.rstrip("s"), desc=label)
        elif heartbeat_s > 0:
            self._thread = threading.Thread(target=self._beat, args=(heartbeat_s,), daemon=True)
            self._thread.start()

    def elapsed(self) -> float:
        """Seconds since the start."""
        return self._clock() - self._start

    def status(self) -> str:
        """The figures now (see :func:`figures`)."""
        return figures(self.done, self.total, self.elapsed(), self.unit, self.initial)

    def update_to(self, done: float) -> None:
        """Set the work done (it never goes back).

        :param done: work done so far, in ``unit``.
        """
        with self._lock:
            step = max(0.0, float(done) - self.done)
            self.done += step
            if self._bar is not None and step:
                self._bar.update(step)

    def put(self, item: tuple[str, float]) -> None:
        """``update_to(item[1])``: a progress queue's interface, so that
        :class:`agents.training.callbacks.QueueProgressCallback` can report to this directly.

        :param item: ``(name, work done)``.
        """
        self.update_to(item[1])

    def advance(self, amount: float) -> None:
        """Add ``amount`` to the work done.

        :param amount: work just done, in ``unit``.
        """
        self.update_to(self.done + amount)

    def finished(self, what: str) -> None:
        """Report a finished piece of work with the figures (printed above a bar).

        :param what: e.g. ``"run 2/15 finished: shielded seed 1: ..."``.
        """
        if not self.enabled:
            return
        line = f"[{self.label}] {what}; {self.status()}"
        if self._bar is not None:
            self._bar.write(line)
        else:
            self._emit(line)

    def _beat(self, interval: float) -> None:
        while not self._stop.wait(interval):
            extra = f"; {self._detail()}" if self._detail is not None else ""
            self._emit(f"[{self.label}] {duration(self.elapsed())}: {self.status()}{extra}")

    def close(self, complete: bool = True) -> None:
        """Stop the heartbeat and the bar, and print the total time off a terminal.

        :param complete: False: the work stopped early (an error, Ctrl-C), and the line says so.
        """
        if not self.enabled or self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._bar is not None:
            self._bar.close()
        else:
            done = f"{self.done:,.0f}/{self.total:,.0f} {self.unit}"
            how = "done" if complete else "stopped"
            self._emit(f"[{self.label}] {how}: {done} in {duration(self.elapsed())}")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(complete=exc_type is None)
