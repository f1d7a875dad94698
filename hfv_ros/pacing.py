"""A fixed-rate loop that measures itself: a step on absolute deadlines of the monotonic clock.

The realtime plant steps here, in a thread of its own, rather than on an executor timer: a timer
callback waits behind every delivery queued before it (15 a step at 1 kHz in one process), and
its next call is computed from when the last one ran. Here tick ``i`` is due at
``anchor + i * period`` whatever happened before, and the thread sleeps until then
(``time.sleep``: ``clock_nanosleep`` on the monotonic clock).

**A missed deadline.** A tick that wakes late is taken at once. One later than a whole period
is an *overrun*: the ticks it missed are not made up in a burst (that would fly several periods
of the vehicle in one instant); the grid is re-anchored at it, so the flight from there on runs
that much behind the wall clock. Every tick's lateness is kept (percentiles at the end), and
each overrun is counted.

**Scheduling.** Where the process may, the thread runs ``SCHED_FIFO`` at ``priority`` (it
sleeps between ticks, so it cannot starve the machine) and pinned to one CPU; its timer slack is
set to 1 ns (the default 50 us delays every wake-up). When that is not permitted, the loop runs
with ordinary scheduling and :attr:`Pacer.scheduling` says why, in one line. The interpreter's
switch interval is lowered while the loop runs, so that a thread holding the GIL (the executor,
delivering messages) hands it over within ``SWITCH_INTERVAL_S`` rather than Python's 5 ms.

Pure Python (no rclpy).
"""
from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
from array import array
from typing import Callable

import numpy as np

#: prctl(2): the calling thread's timer slack, in ns.
PR_SET_TIMERSLACK = 29
#: While a loop runs: how long a thread holding the GIL keeps it from the loop's thread at most.
SWITCH_INTERVAL_S = 1e-4

_PRCTL: Callable[..., int] | None
try:
    _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:  # not Linux
    _PRCTL = None


def configure_thread(priority: int, cpu: int) -> str:
    """Real-time scheduling (``priority`` > 0) and CPU affinity (``cpu`` >= 0, or -1: the last CPU
    this process may use) for the calling thread; returns one line saying what it got."""
    got = []
    if _PRCTL is not None:
        _PRCTL(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            got.append(f"SCHED_FIFO priority {priority}")
        except (OSError, AttributeError) as e:
            got.append(f"ordinary scheduling (SCHED_FIFO {priority} not permitted: {getattr(e, 'strerror', e)})")
    else:
        got.append("ordinary scheduling (realtime.priority 0)")
    try:
        allowed = sorted(os.sched_getaffinity(0))
        target = allowed[-1] if cpu < 0 else cpu
        os.sched_setaffinity(0, {target})
        got.append(f"pinned to CPU {target}")
    except (OSError, AttributeError, IndexError) as e:
        got.append(f"not pinned ({getattr(e, 'strerror', e)})")
    return ", ".join(got)


class Pacer:
    """Calls ``step(i)`` for tick ``i`` = 1, 2, ... at ``anchor + i * period_ns`` (the anchor: when
    :meth:`go` is called) until ``step`` returns False or :meth:`stop`. An exception in ``step``
    ends the loop and is handed to ``on_error`` (in the loop's thread), so that the caller can end
    what it was running instead of waiting for ticks that no longer come."""

    def __init__(self, period_ns: int, step: Callable[[int], bool], *, priority: int = 0, cpu: int = -1,
                 name: str = "pacer", on_error: Callable[[BaseException], None] | None = None):
        self.period_ns = int(period_ns)
        self.step = step
        self.on_error = on_error
        self.error: BaseException | None = None
        self._anchor = 0  # set by go()
        self.priority, self.cpu, self.name = priority, cpu, name
        self.lateness_ns = array("q")  # each tick's, in ns
        self.ticks = 0  # ticks taken
        self.overruns = 0  # ticks later than a whole period (the grid re-anchored after each)
        self.first_ns = self.last_ns = 0  # when the first and the last tick ran
        self.scheduling = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._go = self._configured = threading.Event()
        self.done = threading.Event()

    def prepare(self, timeout_s: float = 5.0) -> str:
        """Start the loop's thread, which sets its scheduling and waits for :meth:`go`; returns
        what it got (:attr:`scheduling`), so that it can be said before the first tick."""
        self._go = threading.Event()
        self._configured = threading.Event()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        self._configured.wait(timeout_s)
        return self.scheduling

    def go(self) -> None:
        """Tick 1 is due one period from now."""
        self._anchor = time.monotonic_ns()
        self._go.set()

    def start(self) -> None:
        """:meth:`prepare` and :meth:`go` at once."""
        self.prepare()
        self.go()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and not self._go.is_set():
            self._go.set()

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        self.scheduling = configure_thread(self.priority, self.cpu)
        self._configured.set()
        self._go.wait()
        if self._stop.is_set():  # stopped before go(): no tick
            self.done.set()
            return
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, SWITCH_INTERVAL_S))
        try:
            anchor, base, i = self._anchor, 0, 0
            while True:
                i += 1
                due = anchor + (i - base) * self.period_ns
                now = time.monotonic_ns()
                if now < due:
                    time.sleep((due - now) * 1e-9)
                    now = time.monotonic_ns()
                if self._stop.is_set():
                    return
                late = now - due
                self.lateness_ns.append(late)
                if late > self.period_ns:
                    self.overruns += 1
                    anchor, base = now, i
                self.first_ns = self.first_ns or now
                self.last_ns = now
                self.ticks = i
                try:
                    more = self.step(i)
                except Exception as e:  # the loop cannot go on: say so to whoever waits for it
                    self.error = e
                    if self.on_error is None:
                        raise
                    self.on_error(e)
                    return
                if not more:
                    return
        finally:
            sys.setswitchinterval(switch)
            self.done.set()

    def achieved_rate_hz(self) -> float | None:
        """Ticks a second between the first tick and the last (None before two)."""
        if self.ticks < 2 or self.last_ns <= self.first_ns:
            return None
        return (self.ticks - 1) * 1e9 / (self.last_ns - self.first_ns)

    def lateness_us(self) -> dict:
        """Tick lateness: p50, p99 and max in microseconds (None before a tick)."""
        # a copy (one slice, under the GIL): a view of the array would make the loop's next append,
        # in its own thread, fail with "cannot resize an array that is exporting buffers"
        return percentiles_us(np.frombuffer(self.lateness_ns[:], dtype=np.int64))


def percentiles_us(ns: np.ndarray) -> dict:
    """``{p50, p99, max}`` of durations in ns, in microseconds rounded to 0.1 (None when empty)."""
    a = np.asarray(ns, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": round(p50 * 1e-3, 1), "p99": round(p99 * 1e-3, 1), "max": round(float(a.max()) * 1e-3, 1)}
