"""Figure-7-style sheets of a run (matplotlib, Agg): states with commands, rates, Nys, mu,
elevator, each disturbance channel with its estimate, and the adaptation (Theta1, Theta2)
of the laws that adapt; retunes and law switches marked on the time axis."""
from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

#: What the sheet draws a disturbance channel against: ``xdot = A x + B u + d``, so each
#: ``d_i`` has the unit of its state's rate.
DISTURBANCES = (("d1", "alpha's rate", "rad/s"), ("d2", "q's acceleration", "rad/s^2"),
                ("d3", "theta's rate", "rad/s"))
#: Theta1's components (``u = Theta2 u_ndi + Theta1 . x``, u and x in rad, rad/s, rad).
THETA1 = (("alpha", "rad/rad"), ("q", "rad/(rad/s)"), ("theta", "rad/rad"))
FLOWN, COMMAND, ESTIMATE = "tab:blue", "k", "tab:orange"
#: Theta1's components, then Theta2: none of them the law switch's purple.
THETA_COLOURS = ("tab:green", "tab:red", "tab:cyan", "tab:brown")
#: How a retune and a law switch cross every panel.
MARK_STYLE: dict[bool, dict[str, Any]] = {False: {"color": "0.35", "ls": "-.", "lw": 0.9},
                                          True: {"color": "tab:purple", "ls": "-", "lw": 1.3}}


class Mark(NamedTuple):
    """A time the flight changed: a retune, or (``law_switch``) a change of ``law``."""

    t_s: float
    label: str
    law_switch: bool = False


def figure(series: Mapping[str, np.ndarray], r: np.ndarray, title: str, path: str | None = None, *,
           marks: Sequence[Mark | tuple] = ()):
    """Draw one run; write it to ``path`` (PNG) when given; return the matplotlib Figure.

    ``series``: ``t`` (s); ``x`` (n, 3) and ``u`` (n,) in rad, rad/s; ``d`` (n, 3) the true
    disturbance; ``y`` (n, 7) the outputs; ``dhat`` (n, 3) the observer's estimate, only for
    a law with an observer (else absent or None: nothing to compare ``d`` with); ``theta1``
    (n, 3) and ``theta2`` (n,), only for a law that adapts (else absent: no adaptation row).
    Angles are drawn in deg, the disturbances in rad units. ``r``: the command (rad, rad/s,
    rad). ``marks``: :class:`Mark` or ``(t_s, label[, law_switch])``, each a line across every
    panel, numbered above the top row and named in the key below the sheet.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    t = series["t"]
    x, y = series["x"], series["y"]
    dhat, theta1 = series.get("dhat"), series.get("theta1")
    drawn = [Mark(*m) for m in marks]
    deg = np.degrees
    adaptive = theta1 is not None
    fig = Figure(figsize=(14, 14.5 if adaptive else 12), layout="constrained")
    grid = fig.add_gridspec(5 if adaptive else 4, 3)
    first = fig.add_subplot(grid[0, 0])
    axes = [[first if (i, j) == (0, 0) else fig.add_subplot(grid[i, j], sharex=first) for j in range(3)]
            for i in range(4)]
    names, units = ("alpha", "q", "theta"), ("deg", "deg/s", "deg")
    for i in range(3):
        ax = axes[0][i]
        ax.plot(t, deg(x[:, i]), color=FLOWN)
        ax.axhline(deg(r[i]), color=COMMAND, ls="--", lw=0.8)
        ax.set_ylabel(f"{names[i]} ({units[i]})")
    for i, (col, name, unit) in enumerate(((0, "alpha_dot", "deg/s"), (4, "q_dot", "deg/s^2"),
                                           (None, "theta_dot", "deg/s"))):
        v = y[:, col] if col is not None else np.gradient(x[:, 2], t)
        axes[1][i].plot(t, deg(v), color=FLOWN)
        axes[1][i].set_ylabel(f"{name} ({unit})")
    axes[2][0].plot(t, y[:, 6], color=FLOWN)
    axes[2][0].set_ylabel("Nys (g)")
    axes[2][1].plot(t, deg(y[:, 5]), color=FLOWN)
    axes[2][1].set_ylabel("mu (deg)")
    axes[2][2].plot(t, deg(series["u"]), color=FLOWN)
    axes[2][2].set_ylabel("elevator command (deg)")
    for i, (name, what, unit) in enumerate(DISTURBANCES):
        ax = axes[3][i]
        ax.plot(t, series["d"][:, i], color=FLOWN)
        if dhat is not None:
            ax.plot(t, dhat[:, i], color=ESTIMATE, ls="--")
        ax.set_ylabel(f"{name}{', dhat' + name[1] if dhat is not None else ''}, {what} ({unit})")
    key = [(Line2D([], [], color=FLOWN), "flown (truth); d panels: the disturbance applied"),
           (Line2D([], [], color=COMMAND, ls="--", lw=0.8), "command")]
    if dhat is not None:
        key.append((Line2D([], [], color=ESTIMATE, ls="--"), "observer's estimate dhat"))
    flat = [ax for row in axes for ax in row]
    if theta1 is not None:  # adaptive
        a1, a2 = fig.add_subplot(grid[4, :2], sharex=first), fig.add_subplot(grid[4, 2], sharex=first)
        for j, (name, unit) in enumerate(THETA1):
            a1.plot(t, theta1[:, j], color=THETA_COLOURS[j], label=f"Theta1[{name}] ({unit})")
        a1.set_ylabel("Theta1 (rad per state unit)")
        a1.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3, fontsize=9, frameon=False,
                  borderaxespad=0.2)
        a2.plot(t, series["theta2"], color=THETA_COLOURS[3])
        a2.set_ylabel("Theta2 (dimensionless)")
        flat += [a1, a2]
        bottom = [a1, a2]
    else:
        bottom = axes[3]
    for ax in flat:
        ax.grid(True, lw=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)  # an offset ('+1') hides what Theta2 reads
        if ax not in bottom:
            ax.tick_params(labelbottom=False)
    for ax in bottom:
        ax.set_xlabel("t (s)")
    mark_labels = [f"{n}: t = {m.t_s:.3f} s, {'law switch' if m.law_switch else 'retune'}: {m.label}"
                   for n, m in enumerate(drawn, 1)]
    for n, (m, label) in enumerate(zip(drawn, mark_labels), 1):
        style = MARK_STYLE[m.law_switch]
        for ax in flat:
            ax.axvline(m.t_s, label=label, **style)
        for ax in axes[0]:
            ax.annotate(str(n), xy=(m.t_s, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 2),
                        textcoords="offset points", ha="center", va="bottom", fontsize=9, color=style["color"])
    # the title heads the key: constrained layout would lay a suptitle over an outside legend
    fig.legend(*zip(*key), loc="outside upper center", ncol=len(key), fontsize=9, frameon=False, title=title,
               title_fontsize=12)
    if drawn:
        handles = [Line2D([], [], **MARK_STYLE[m.law_switch]) for m in drawn]
        fig.legend(handles, mark_labels, loc="outside lower left", ncol=1 if len(drawn) < 4 else 2, fontsize=9,
                   frameon=False)
    if path is not None:
        fig.savefig(path, dpi=90)
    return fig
