"""What the command-line tools share: the scenario and parameter arguments, generated from the
same tables the code uses (the scenarios, the laws, the schema), and how they become a run."""
from __future__ import annotations

import argparse
import functools
import math
import os
import sys
from typing import Any, Callable

from hfv_plant.schema import did_you_mean, parse_assignment, parse_value

from hfv_control.core.base import LAWS
from hfv_control.sim.scenarios import SCENARIOS, run_parameters


class ToolParser(argparse.ArgumentParser):
    """Every tool's parser (its subcommands' too): bad input gets the one line and exit status 2
    the README promises, ``hfv-sim: error: <what> (see hfv-sim --help)``, not argparse's usage
    lines first (a script's log or a terminal shows the reason, ``--help`` the usage). The line
    starts with the tool's name, the hint names the subcommand's help (``hfv-param set --help``);
    a choice not among the allowed ones gets the nearest (did you mean ...?)."""

    def error(self, message: str):
        tool = self.prog.split()[0]  # a subcommand's prog is "<tool> <verb>"
        self.exit(2, f"{tool}: error: {message} (see {self.prog} --help)\n")

    def _check_value(self, action, value):
        # argparse's one check of a value against choices (options and subcommands): its
        # message, with the nearest choice to a mistyped value
        try:
            super()._check_value(action, value)
        except argparse.ArgumentError as e:
            if not isinstance(value, str):
                raise
            raise argparse.ArgumentError(action, e.message + did_you_mean(value, map(str, action.choices))) from None


def console(main: Callable[..., int]) -> Callable[..., int]:
    """A tool's ``main``: its output cut short by a closed pipe (``hfv-sim ... | head -1``) ends
    it quietly with status 1, as a Unix tool ends, after its own clean-up (a bag closed) has run,
    instead of a BrokenPipeError traceback."""
    @functools.wraps(main)
    def run(*args, **kwargs) -> int:
        try:
            return main(*args, **kwargs)
        except BrokenPipeError:
            if not _reader_gone(sys.stdout):
                raise  # another pipe than stdout: a fault to report
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's last flush too
            return 1
    return run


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
