"""What the command-line tools share: the scenario and parameter arguments, generated from the
same tables the code uses (the scenarios, the laws, the schema), and how they become a run."""
from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import re
import sys
import warnings
from typing import Any, Callable

from hfv_plant.schema import did_you_mean, parse_assignment, parse_value

from hfv_control.core.base import LAWS
from hfv_control.core.projection import ProjectionWarning
from hfv_control.sim.scenarios import SCENARIOS, run_parameters


class ToolParser(argparse.ArgumentParser):
    """Every tool's parser (its subcommands' too): bad input gets the one line and exit status 2
    the README promises, ``hfv-sim: error: <what> (see hfv-sim --help)``, not argparse's usage
    lines first (a script's log or a terminal shows the reason, ``--help`` the usage). The line
    starts with the tool's name, the hint names the subcommand's help (``hfv-param set --help``);
    a choice not among the allowed ones gets the nearest (did you mean ...?)."""

    def error(self, message: str):
        tool = self.prog.split()[0]  # a subcommand's prog is "<tool> <verb>"
        bad = _INVALID_CHOICE.search(message)  # argparse's message for a value not among the choices
        if bad is not None:
            message += did_you_mean(bad["value"], re.findall(r"'([^']*)'", bad["choices"]))
        self.exit(2, f"{tool}: error: {message} (see {self.prog} --help)\n")


_INVALID_CHOICE = re.compile(r"invalid choice: '(?P<value>[^']*)' \(choose from (?P<choices>.*)\)")


class ToolError(Exception):
    """A tool's refusal or failure, said in one line (``<tool>: error: <message>``) by
    :func:`console`, which then exits with ``status`` (2: bad input; 1: a run that failed)."""

    def __init__(self, message: str, status: int = 2):
        super().__init__(message)
        self.status = status


class Interrupted(Exception):
    """Ctrl-C (or SIGTERM) with something to say of what is left (``<tool>: interrupted: ...``)."""


@contextlib.contextmanager
def writes():
    """Writing a tool's outputs (JSON, CSV, a figure): a file it cannot write is a ToolError naming
    it, exit 2."""
    try:
        yield
    except OSError as e:
        raise ToolError(f"cannot write {e.filename}: {e.strerror}") from None


def console(prog: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """A tool's ``main``, ending as every tool of the package ends: a :class:`ToolError` in one line
    with its status; Ctrl-C (KeyboardInterrupt, or :class:`Interrupted` with a note) as
    ``<tool>: interrupted`` and status 130; its output cut short by a closed pipe (``hfv-sim ... |
    head -1``) quietly with status 1, as a Unix tool ends, after its own clean-up (a bag closed)
    has run, instead of a BrokenPipeError traceback. A law's :class:`ProjectionWarning` is one line
    on stderr (``hfv_control: warning: ...``), once, not Python's file, line and source at every
    place that builds the law."""
    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(*args, **kwargs) -> int:
            warnings.formatwarning = _format_warning
            # once however many times the law is built; appended, so that a -W filter of the user's wins
            warnings.filterwarnings("once", category=ProjectionWarning, append=True)
            try:
                return main(*args, **kwargs)
            except ToolError as e:
                print(f"{prog}: error: {e}", file=sys.stderr)
                return e.status
            except Interrupted as e:
                print(f"\n{prog}: interrupted: {e}", file=sys.stderr)
                return 130
            except KeyboardInterrupt:
                print(f"\n{prog}: interrupted", file=sys.stderr)
                return 130
            except BrokenPipeError:
                if not _reader_gone(sys.stdout):
                    raise  # another pipe than stdout: a fault to report
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's last flush too
                return 1
        return run
    return wrap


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


def require_positive(ap: ToolParser, option: str, value: float) -> None:
    """Refuse (argparse's exit 2) an ``option`` value that is not a finite number above 0:
    ``nan <= 0`` is False, so a plain comparison lets nan through."""
    if not (math.isfinite(value) and value > 0):
        ap.error(f"{option} must be a finite number > 0, got {value}")


def add_scenario_arguments(ap: ToolParser, *, default_scenario: str = "paper_harsh",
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
