"""Plain-text tables of scored runs, with the paper's numbers beside ours; one table renderer."""
from __future__ import annotations

import json
import sys
from typing import Iterable, Mapping, Sequence

# "diverged" is a metric, defined with the others; every table says it of the same flights
from hfv_plant.metrics import DIVERGED_RAD, diverged  # noqa: F401 (re-exported)

#: Table 3 (harsh model) and Table 4 (ideal model, hybrid law) of the paper.
PAPER_TABLE3 = {
    "nominal": dict(ts_max_s=7.95, ts_min_s=5.01, ess_max=0.03, ess_min=0.0003, ov_max_pct=30.56, ov_min_pct=18.18),
    "adaptive": dict(ts_max_s=7.99, ts_min_s=5.10, ess_max=0.001, ess_min=0.0002, ov_max_pct=13.89, ov_min_pct=0.005),
    "hybrid": dict(ts_max_s=5.28, ts_min_s=1.61, ess_max=0.0004, ess_min=0.0001, ov_max_pct=7.50, ov_min_pct=0.03),
}
PAPER_TABLE4_IDEAL = dict(ts_max_s=5.15, ts_min_s=2.51, ess_max=0.0003, ess_min=0.0001,
                          ov_max_pct=3.96, ov_min_pct=0.001)

#: Which paper table row corresponds to (scenario, law).
def paper_row(scenario: str, law: str) -> dict | None:
    if scenario == "paper_harsh":
        return PAPER_TABLE3.get(law)
    if scenario == "paper_ideal" and law == "hybrid":
        return PAPER_TABLE4_IDEAL
    return None


def write_json(obj, dest: str, *, indent: int = 2) -> None:
    """``obj`` as JSON to the file ``dest``, or to stdout for ``-``."""
    if dest == "-":
        json.dump(obj, sys.stdout, indent=indent)
        print()
        return
    with open(dest, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=indent)


def render(head: Sequence[str], rows: Sequence[Sequence[str]], *, left: int | Iterable[int] = 1,
           markdown: bool = False) -> str:
    """A table: aligned text (the first ``left`` columns, or the columns ``left`` names, to the
    left, the others to the right), or markdown."""
    if markdown:
        def cells(row):  # an empty cell as "| |"
            return "|" + "|".join(f" {c} " if str(c) else " " for c in row) + "|"
        return "\n".join([cells(head), "|" + "---|" * len(head)] + [cells(r) for r in rows])
    lefts = set(range(left)) if isinstance(left, int) else set(left)
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]

    def line(row):
        return "  ".join(str(c).ljust(w) if i in lefts else str(c).rjust(w)
                         for i, (c, w) in enumerate(zip(row, widths))).rstrip()
    return "\n".join([line(head), "  ".join("-" * w for w in widths)] + [line(r) for r in rows])


def fmt_ts(m: Mapping, places: int = 2, unit: str = " s") -> str:
    """A channel's settling cell from its metrics (a ChannelMetrics dict): diverged, not
    settled, the time (``places`` decimals, then ``unit``), or '-' for a channel with no step."""
    if diverged(m):
        return "diverged"
    if m["settled"] is None:
        return "-"
    return f"{m['ts_s']:.{places}f}{unit}" if m["settled"] else "not settled"


def fmt_num(v, spec: str) -> str:
    """``v`` in ``spec``; a fixed-point spec gives way to 3 significant digits from 1e6 on (a departed
    flight's overshoot, 4.8e+16 %, rather than 17 digits that break the columns)."""
    if v is None:
        return "-"
    return format(v, ".3g" if spec.endswith("f") and abs(v) >= 1e6 else spec)


def fmt_ov(v) -> str:
    """An overshoot cell (%), ours and the paper's alike (one rule, so that a column compares
    digit for digit): 2 decimals, as the paper's Tables 3 and 4 give most of theirs (30.56,
    18.18, 7.50); a value that 2 decimals would show as 0.00..0.09 gets 2 significant digits
    instead (an exponent below 1e-4, as the ess cells), so that the paper's 0.005, 0.03 and 0.001
    read as it gives them (not 0.01, 0.03, 0.00) and ours keep as many; 0 is 0.00. From 1e6 on
    (a departed flight) 3 significant digits, as :func:`fmt_num` gives."""
    if v is not None and v != 0 and round(abs(v), 2) < 0.1:
        return format(v, ".2g")
    return fmt_num(v, ".2f")


def channel_table(result: Mapping) -> str:
    """One run: a row per channel."""
    rows = [[name, fmt_ts(m), fmt_num(m["ess"], ".3e"),
             fmt_ov(m["ov_pct"]) + (" %" if m["ov_pct"] is not None else "")]
            for name, m in result["channels"].items()]
    return render(["channel", "ts", "ess (rad)", "ov"], rows)


def _summary_cells(s: Mapping, channels: Mapping | None = None) -> list[str]:
    """``s``: a run's summary; ``channels``: its channels' metrics, which say whether a run with no
    scored step (theta_c = 0, metrics.channels = []) diverged anyway."""
    if not s["channels"]:  # nothing scored settles or not: the run may still have departed
        ts_max = "diverged" if any(diverged(m) for m in (channels or {}).values()) else "no step"
    else:
        ts_max = ("diverged" if diverged(s) else
                  "not settled" if not s["all_settled"] else f"{s['ts_max_s']:.2f}")
    return [ts_max, fmt_num(s["ts_min_s"], ".2f"), fmt_num(s["ess_max"], ".1e"), fmt_num(s["ess_min"], ".1e"),
            fmt_ov(s["ov_max_pct"]), fmt_ov(s["ov_min_pct"])]


def _paper_cells(row: Mapping | None) -> list[str]:
    if row is None:
        return ["-"] * 6
    return [f"{row['ts_max_s']:.2f}", f"{row['ts_min_s']:.2f}", f"{row['ess_max']:.1e}", f"{row['ess_min']:.1e}",
            fmt_ov(row["ov_max_pct"]), fmt_ov(row["ov_min_pct"])]


HEADERS = ["ts,max s", "ts,min s", "ess,max", "ess,min", "ov,max %", "ov,min %"]


#: The paper's flights last 20 s: its rows go beside flights as long (ts, and ess over the last
#: 2 s, mean something else in a 2 s flight).
PAPER_DURATION_S = 20.0


def comparison_table(results: Iterable[Mapping], *, markdown: bool = False) -> str:
    """Table-3/4 style: per run, our summary then the paper's matching row, for a flight of the
    scenario as configured and as long as the paper's (a note says when one was left out: a run
    with parameters changed from its scenario's, ``changed_from_scenario``, is another flight)."""
    rows: list[list[str]] = []
    other: set[float] = set()
    changed: set[str] = set()
    short: set[tuple[float, float]] = set()
    unknown = False
    for r in results:
        d, w = r.get("duration_s"), r.get("ess_window_s")
        if d is not None and w is not None and d <= w:
            short.add((d, w))
        rows.append([r["scenario"], r["law"], "ours"] + _summary_cells(r["summary"], r.get("channels")))
        paper = paper_row(r["scenario"], r["law"])
        if paper is None:
            continue
        # a flight retuned mid-air is not the scenario's either (None: could not be compared)
        diff = r.get("changed_from_scenario")
        retuned = {t["parameter"] for t in r.get("retunes") or ()}
        if diff is None:
            unknown = True
        elif diff or retuned:
            changed.update(diff, retuned)
        elif d is not None and d != PAPER_DURATION_S:
            other.add(d)
        else:
            rows.append(["", "", "paper"] + _paper_cells(paper))
    table = render(["scenario", "law", ""] + HEADERS, rows, left=3, markdown=markdown)
    sep = "\n\n" if markdown else "\n"
    if other:
        table += sep + (f"(the paper's rows go beside {PAPER_DURATION_S:g} s flights, as the paper's;"
                        f" not beside these of {', '.join(f'{d:g}' for d in sorted(other))} s)")
    for d, w in sorted(short):
        table += sep + (f"(a {d:g} s flight cannot settle with a {w:g} s steady-state window, metrics.ess_window_s:"
                        f" the window holds the initial error)")
    if unknown:
        table += sep + "(the paper's rows go beside its scenarios as configured; not beside flights whose parameters" \
                       " could not be compared with the scenario's)"
    if changed:
        names = sorted(changed)
        table += sep + (f"(the paper's rows go beside its scenarios as configured; not beside flights with "
                        f"{', '.join(names[:6])}{', ...' if len(names) > 6 else ''} changed)")
    return table
