"""Progress on stderr that suits a terminal and a log alike (tqdm, one decision for every tool).

On a terminal, a bar redrawn in place::

    hfv-montecarlo:  33%|███▎      | 300/900 runs [00:04<00:09]

Anywhere else (a file, a pipe, a CI log) a redrawn bar is carriage returns in the text, so:
plain lines, one every :data:`LOG_EVERY_S` seconds and the last when the task ends::

    hfv-montecarlo: 300/900 runs (33 %), 00:10 elapsed, 00:20 left
"""
from __future__ import annotations

import sys

from tqdm import tqdm

#: Seconds between two lines in a log: a line a minute would leave a long task silent for
#: long, one a second would bury the log.
LOG_EVERY_S = 10.0
#: Seconds between two redraws of a terminal's bar: smooth to read, and a redraw costs the
#: in-process ROS loop (whose thread draws it) nothing it would notice.
TTY_EVERY_S = 0.5


class _Lines:
    """A log's side of tqdm: tqdm redraws its line in place (``'\\r' + text + padding``), here
    each redraw is a line of its own; tqdm's closing newline ends no line and is dropped."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        line = text.lstrip("\r").rstrip()
        if line:
            self.stream.write(line + "\n")
            self.stream.flush()

    def flush(self) -> None:
        self.stream.flush()


def progress_meter(total: float, *, label: str, counter: str, show: bool = True, after_s: float = 0.0,
             stream=None, every_s: float = LOG_EVERY_S) -> tqdm:
    """A tqdm progress on ``stream`` (default stderr), advanced with ``update(n)``, ended with ``close()``.

    ``counter`` is the count's part of the line in tqdm's format fields (``"{n_fmt}/{total_fmt}
    runs"``, ``"t = {n:.2f} / {total:.2f} s"``), after ``label:``. ``show`` False: nothing at all
    (``update`` and ``close`` still work). Nothing shows before the task has run ``after_s``
    seconds (a short task stays quiet; 0: from the start). On a terminal, then, the bar;
    elsewhere a plain line each time ``every_s`` seconds have passed since the last line (or the
    start), a first one at once when ``after_s`` is 0, and the last when the task ends if one
    came before it.
    """
    stream = sys.stderr if stream is None else stream
    if getattr(stream, "isatty", lambda: False)():
        return tqdm(total=total, desc=label, file=stream, disable=not show, delay=after_s,
                    mininterval=TTY_EVERY_S, dynamic_ncols=True,
                    bar_format="{desc}: {percentage:3.0f}%|{bar}| " + counter + " [{elapsed}<{remaining}]")
    # miniters=1: a line as soon as every_s have passed (tqdm's adaptive count would wait for
    # as many updates as the last interval had, and its monitor thread would print in between)
    return tqdm(total=total, desc=label, file=_Lines(stream), disable=not show, delay=after_s,
                mininterval=every_s, miniters=1,
                bar_format="{desc}: " + counter + " ({percentage:.0f} %), {elapsed} elapsed, {remaining} left")
