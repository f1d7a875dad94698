"""SIGINT and SIGTERM as a request to stop, for every process of the package.

rclpy's own handler shuts the context down at once, possibly inside a callback, whose next
publish then fails ("publisher's context is invalid") and is logged as FATAL. Here a signal
only sets a flag: the spin loop sees it between callbacks, ends, destroys its nodes and shuts
rclpy down itself, so Ctrl-C never prints a traceback and a bag being written is closed.
Initialise rclpy with ``signal_handler_options=SignalHandlerOptions.NO`` (:func:`rclpy_init`).

SIGUSR1 prints the Python stack of every thread to stderr and the process goes on
(``kill -USR1 <pid>``, :mod:`faulthandler`): what a process that does not stop is doing.
A node's teardown (after its spin loop has ended) runs under :func:`exit_if_stuck`: stuck
there for :data:`TEARDOWN_S`, the process prints the same stacks and exits 1.
"""
from __future__ import annotations

import faulthandler
import signal
import sys
import threading

_STOP = threading.Event()
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _handler(signum, frame) -> None:
    _STOP.set()


def install(keep: bool = False) -> dict:
    """Make SIGINT and SIGTERM set the stop flag (main thread only); returns the handlers
    replaced, for :func:`restore`. Clears a flag left from before unless ``keep`` (a node
    executable keeps the Ctrl-C that came while it was still importing, see :func:`launch`)."""
    if not keep:
        _STOP.clear()
    _stacks_on_sigusr1()
    return {sig: signal.signal(sig, _handler) for sig in _SIGNALS}


def launch(module: str, attr: str = "main") -> int:
    """A node executable's entry point: the stop handlers go in first, then the node's module is
    imported (rclpy, numpy and numba take seconds to import on a loaded machine) and its ``main``
    runs. A Ctrl-C during the import is not a ``KeyboardInterrupt`` traceback but a request to
    stop, which the node honours as soon as it can; one before ``main`` ends the process (0)."""
    import importlib
    install()
    target = getattr(importlib.import_module(module), attr)
    if stop_requested():
        return 0
    try:
        return target()
    finally:
        ignore()


def ignore() -> None:
    """SIGINT and SIGTERM ignored from here on: a node executable whose work is done and gets a
    stop as it exits (``ros2 launch`` stops every node when the flight ends) exits with its own
    status. Python restores a handler of its own to the default when it finalises, so a signal
    then would kill the process (status -2); an ignored one stays ignored."""
    for sig in _SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def _to_stderr(arm, *args, **kwargs) -> None:
    """``arm(*args, file=<the process's own stderr>, **kwargs)``, a faulthandler call: its file
    descriptor is where a node's log goes. Nothing when there is none (a GUI interpreter, or
    no usable file descriptor behind it)."""
    if sys.__stderr__ is None:
        return
    try:
        arm(*args, file=sys.__stderr__, **kwargs)
    except (OSError, ValueError, RuntimeError):
        pass


def _stacks_on_sigusr1() -> None:
    """SIGUSR1: every thread's stack to the process's stderr."""
    if hasattr(signal, "SIGUSR1"):
        _to_stderr(faulthandler.register, signal.SIGUSR1, all_threads=True)


#: How long a node's teardown (executor, node, rclpy: each waits on DDS) may take: well under a
#: second here, so this is only ever reached by a call that does not return.
TEARDOWN_S = 20.0


def exit_if_stuck(seconds: float = TEARDOWN_S) -> None:
    """Still running ``seconds`` from now: print every thread's stack to stderr and exit 1.

    faulthandler's watchdog is a thread of its own that needs no GIL, so it fires even when
    the stuck call is C code holding it. :func:`cancel_exit_if_stuck` disarms it."""
    _to_stderr(faulthandler.dump_traceback_later, seconds, exit=True)


def cancel_exit_if_stuck() -> None:
    faulthandler.cancel_dump_traceback_later()


def restore(saved: dict) -> None:
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def request_stop() -> None:
    """What a signal does, for code that decides to stop (e.g. a worker told to leave)."""
    _STOP.set()


def stop_requested() -> bool:
    return _STOP.is_set()


def clear() -> None:
    _STOP.clear()


def interrupt_on_sigterm() -> None:
    """For code without a spin loop (offline tools): SIGTERM raises KeyboardInterrupt, like Ctrl-C."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)


def rclpy_init(args: list[str] | None = None, **kwargs) -> None:
    """``rclpy.init`` without rclpy's signal handlers (see the module docstring)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
