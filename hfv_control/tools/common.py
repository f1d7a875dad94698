"""What the command-line tools share: the scenario and parameter arguments, generated from the
same tables the code uses (the scenarios, the laws, the schema), and how they become a run."""
from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import warnings
from typing import Any, Callable

from hfv_plant.schema import parse_assignment, parse_value

from hfv_control.core.base import LAWS
from hfv_control.core.projection import ProjectionWarning
from hfv_control.sim.scenarios import SCENARIOS, run_parameters


def console(main: Callable[..., int]) -> Callable[..., int]:
    """A tool's ``main``: its output cut short by a closed pipe (``hfv-sim ... | head -1``) ends
    it quietly with status 1, as a Unix tool ends, after its own clean-up (a bag closed) has run,
    instead of a BrokenPipeError traceback; a law's :class:`ProjectionWarning` is one line on
    stderr (``hfv_control: warning: ...``), once, not Python's file, line and source at every
    place that builds the law."""
    @functools.wraps(main)
    def run(*args, **kwargs) -> int:
        warnings.formatwarning = _format_warning
        # once however many times the law is built; appended, so that a -W filter of the user's wins
        warnings.filterwarnings("once", category=ProjectionWarning, append=True)
        try:
            return main(*args, **kwargs)
        except BrokenPipeError:
            if not _reader_gone(sys.stdout):
                raise  # another pipe than stdout: a fault to report
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's last flush too
            return 1
    return run


_python_format = warnings.formatwarning


def _format_warning(message, category, filename, lineno, line=None) -> str:
    if issubclass(category, ProjectionWarning):
        return f"hfv_control: warning: {message}\n"
    return _python_format(message, category, filename, lineno, line)


def _reader_gone(stream) -> bool:
    """The pipe ``stream`` writes into has no reader any more (poll says POLLERR)."""
    import select
    try:
        poller = select.poll()
        poller.register(stream.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


def require_positive(ap: argparse.ArgumentParser, option: str, value: float) -> None:
    """Refuse (argparse's exit 2) an ``option`` value that is not a finite number above 0:
    ``nan <= 0`` is False, so a plain comparison lets nan through."""
    if not (math.isfinite(value) and value > 0):
        ap.error(f"{option} must be a finite number > 0, got {value}")


def add_scenario_arguments(ap: argparse.ArgumentParser, *, default_scenario: str = "paper_harsh",
                           law: str | None = "--law", sets_help: str = "override one parameter; repeatable") -> None:
    """``--scenario``, ``--law`` (unless None), ``--params-file``, ``--set`` and ``--json``."""
    ap.add_argument("--scenario", default=default_scenario,
                    help=f"one of {', '.join(SCENARIOS)} (default {default_scenario})")
    if law == "--law":
        ap.add_argument("--law", default=None, help=f"one of {', '.join(LAWS)} (default: hybrid)")
    ap.add_argument("--params-file", action="append", default=[], metavar="YAML",
                    help="ROS 2 parameter file (ros__parameters layout); repeatable")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="sets",
                    help=sets_help + " (names: docs/parameters.md; e.g. cascade.w_theta=3)")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON ('-' for stdout)")


def parameters_from(args: argparse.Namespace, *, law: str | None = None, **flags: str | None) -> dict[str, Any]:
    """Validated run parameters from the arguments (raises ParameterError). ``flags`` are the
    parameters given by options of their own (``seed=args.seed``: text, or None when not given),
    read like ``--set`` values."""
    sets = [parse_assignment(s) for s in args.sets]
    sets += [(name, parse_value(text)) for name, text in flags.items() if text is not None]
    return run_parameters(args.scenario, law=law if law is not None else getattr(args, "law", None),
                          params_files=args.params_file, sets=sets)
