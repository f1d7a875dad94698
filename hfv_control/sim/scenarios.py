"""Where the scenario files live and how a run's parameters are assembled.

Order of precedence (later wins): schema defaults, the scenario's
``config/<scenario>.yaml``, ``--params-file``, ``--set``.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping

from hfv_plant.schema import ParameterError, did_you_mean, load_params_file
from hfv_plant.specs import LOOP_SPECS, PLANT_NODE_SPECS

from hfv_control.core.specs import CONTROLLER_NODE_SPECS, SCHEMA

SCENARIOS = ("paper_harsh", "paper_ideal", "paper_command", "paper_realistic")


def config_dir() -> Path:
    """The ``config/`` directory: ``$HFV_CONFIG_DIR``, the source tree, or an install's ``share/hfv_control``."""
    here = Path(__file__).resolve()
    candidates = [Path(os.environ["HFV_CONFIG_DIR"])] if os.environ.get("HFV_CONFIG_DIR") else []
    # a ROS install: the package's share directory in a prefix of the ament index (AMENT_PREFIX_PATH,
    # what ament_index_python searches; read here, so that this module stays free of ROS)
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / "hfv_control").is_file():
            candidates.append(Path(prefix) / "share" / "hfv_control" / "config")
    candidates.append(here.parents[2] / "config")  # the source tree: <repo>/hfv_control/sim/scenarios.py
    candidates.append(Path(sys.prefix) / "share" / "hfv_control" / "config")
    # a colcon install: <prefix>/lib/python3.X/site-packages/hfv_control/sim/scenarios.py
    candidates += [parent / "share" / "hfv_control" / "config" for parent in here.parents[3:7]]
    for c in candidates:
        if (c / "paper_harsh.yaml").is_file():
            return c
    raise ParameterError("cannot find the scenario files (config/*.yaml); set HFV_CONFIG_DIR")


def check_scenario(scenario: str) -> None:
    """Refuse (ParameterError) a name that is not one of :data:`SCENARIOS`, with the nearest."""
    if scenario not in SCENARIOS:
        raise ParameterError(f"unknown scenario '{scenario}': allowed one of {', '.join(SCENARIOS)}"
                             + did_you_mean(scenario, SCENARIOS))


def scenario_file(scenario: str) -> Path:
    check_scenario(scenario)
    return config_dir() / f"{scenario}.yaml"


def run_parameters(scenario: str, *, law: str | None = None, params_files: Iterable[str] = (),
                   sets: Mapping[str, Any] | Iterable[tuple[str, Any]] = ()) -> dict[str, Any]:
    """Validated parameters of one run; raises :class:`ParameterError` on any bad input."""
    p = SCHEMA.defaults()
    for f in (str(scenario_file(scenario)), *params_files):
        try:
            p = SCHEMA.resolve(load_params_file(f), base=p)
        except ParameterError as e:
            text = str(e)
            raise ParameterError(text if text.startswith("params file") else f"params file {f}: {text}") from None
    if law is not None:
        p = SCHEMA.resolve({"law": law}, base=p)
    items = sets.items() if isinstance(sets, Mapping) else sets
    p = SCHEMA.resolve(dict(items), base=p)
    check_consistency(p)
    return p


#: What a run may set apart from its scenario's file and still be that scenario's flight, the one
#: the paper's rows describe: which law and seed, and its length (judged apart: a paper row goes
#: only beside a 20 s flight, hfv_control.io.report.PAPER_DURATION_S).
#: How the nodes ran it (lockstep or realtime, timeouts, who waits for whom, /clock) is not the
#: flight either.
NOT_THE_SCENARIO = frozenset({"scenario", "law", "seed", "duration_s"}) | frozenset(
    s.name for s in (*LOOP_SPECS, *PLANT_NODE_SPECS, *CONTROLLER_NODE_SPECS))


def changed_from_scenario(p: Mapping[str, Any]) -> list[str] | None:
    """The parameters of ``p`` whose value differs from its scenario's (``config/<scenario>.yaml``
    with its law), sorted; None when ``p`` names no known scenario or law. Names the schema does
    not know (a node's own) are not compared."""
    scenario, law = p.get("scenario"), p.get("law")
    if scenario not in SCENARIOS or not isinstance(law, str):
        return None
    try:
        base = run_parameters(scenario, law=law)
    except ParameterError:
        return None

    def norm(v: Any) -> Any:
        return tuple(norm(x) for x in v) if isinstance(v, (list, tuple)) else v

    return sorted(k for k, v in p.items() if k in base and k not in NOT_THE_SCENARIO and norm(v) != norm(base[k]))


def check_consistency(p: Mapping[str, Any]) -> None:
    """Cross-parameter rules a single range cannot express."""
    if p["adaptive.theta2_min"] > p["adaptive.theta2_max"]:
        raise ParameterError(
            f"parameter 'adaptive.theta2_min' = {p['adaptive.theta2_min']} is invalid: allowed"
            f" <= adaptive.theta2_max ({p['adaptive.theta2_max']})")
