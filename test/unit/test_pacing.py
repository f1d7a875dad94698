"""The realtime loop's pacing (hfv_ros.pacing): ticks on absolute deadlines, an overrun
re-anchors the grid instead of bursting the missed ticks, and the loop measures itself."""
from __future__ import annotations

import time

import numpy as np
import pytest

from hfv_ros.pacing import Pacer, configure_thread, percentiles_us

PERIOD_NS = 2_000_000
pytestmark = pytest.mark.realtime  # ticks on the wall clock: alone, after the others (make test)


def fly(ticks: int, slow_at: int | None = None, slow_periods: int = 5):
    seen, at = [], []

    def step(i: int) -> bool:
        seen.append(i)
        at.append(time.monotonic_ns())
        if i == slow_at:
            time.sleep(slow_periods * PERIOD_NS * 1e-9)
        return i < ticks

    pacer = Pacer(PERIOD_NS, step, priority=0, cpu=-1)
    pacer.start()
    assert pacer.done.wait(10.0)
    return pacer, seen, np.array(at) - pacer._anchor  # from the grid's own origin


def test_ticks_come_in_order_on_the_grid_and_the_loop_says_how_late():
    pacer, seen, at = fly(50)
    assert seen == list(range(1, 51)) and pacer.ticks == 50
    # tick i is never early: it is due i periods after the start
    assert all(t >= i * PERIOD_NS for i, t in zip(seen, at))
    lat = pacer.lateness_us()
    assert lat["p50"] <= lat["p99"] <= lat["max"] == round(max(pacer.lateness_ns) * 1e-3, 1)
    assert len(pacer.lateness_ns) == 50 and min(pacer.lateness_ns) >= 0
    rate = pacer.achieved_rate_hz()
    assert rate is not None and rate <= 1e9 / PERIOD_NS * 1.01  # never faster than the grid


def test_an_overrun_is_counted_and_the_missed_ticks_are_not_made_up_in_a_burst():
    """A tick that takes five periods: the next tick is late by more than a period (an overrun);
    the four deadlines it swallowed are not flown back to back (that would fly four periods of
    the vehicle in one instant): the grid starts again from the late tick."""
    pacer, seen, at = fly(40, slow_at=20)
    assert pacer.overruns >= 1
    gaps = np.diff(at[20:26]) / PERIOD_NS  # the ticks after the slow one, in periods
    assert (gaps < 0.3).sum() <= 1, gaps
    assert pacer.achieved_rate_hz() < 1e9 / PERIOD_NS  # the flight fell behind the wall clock, and says so


def test_scheduling_says_what_it_got_in_one_line():
    import threading
    got = []
    t = threading.Thread(target=lambda: got.append(configure_thread(0, -1)))  # not this thread: it stays unpinned
    t.start()
    t.join()
    (line,) = got
    assert line.startswith("ordinary scheduling (realtime.priority 0), pinned to CPU ")
    assert "\n" not in line


def test_percentiles_in_microseconds():
    ns = np.array([1000, 2000, 3000, 4000, 100000])
    assert percentiles_us(ns) == {"p50": 3.0, "p99": round(np.percentile(ns, 99) / 1e3, 1), "max": 100.0}
    assert percentiles_us(np.empty(0)) == {"p50": None, "p99": None, "max": None}


def test_stopped_before_go_the_loop_ends_without_a_tick_or_an_error():
    """A flight ended while state 0 still waits for its readers (a signal, a clash): stop() before go()."""
    pacer = Pacer(PERIOD_NS, lambda i: pytest.fail("no tick after stop()"), priority=0, cpu=-1)
    pacer.prepare()
    pacer.stop()
    assert pacer.done.wait(5.0)
    pacer.join(5.0)
    assert pacer.ticks == 0 and pacer.error is None and pacer.lateness_us()["max"] is None


def test_a_step_that_raises_ends_the_loop_and_is_handed_over():
    """The plant ends its flight 'failed' from on_error instead of waiting for ticks that never come."""
    handed = []

    def step(i: int) -> bool:
        if i == 3:
            raise FloatingPointError("a step that cannot be flown")
        return True

    pacer = Pacer(PERIOD_NS, step, priority=0, cpu=-1, on_error=handed.append)
    pacer.start()
    assert pacer.done.wait(10.0)
    assert pacer.ticks == 3 and [str(e) for e in handed] == ["a step that cannot be flown"]
    assert pacer.error is handed[0]


def test_the_figures_can_be_read_while_the_loop_appends():
    """Another thread (the executor's, ending a flight) reads the lateness while the loop ticks:
    a view of the array would make the loop's next append raise BufferError."""
    pacer = Pacer(200_000, lambda i: i < 500, priority=0, cpu=-1)
    pacer.start()
    while not pacer.done.is_set():
        pacer.lateness_us()
    assert pacer.error is None and pacer.ticks == 500 and len(pacer.lateness_ns) == 500
