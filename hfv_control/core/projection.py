"""Is the adaptive laws' projection box safe? The frozen loop at every corner of it.

The projection keeps ``Theta1_i`` within ``+-theta1_max[i]`` and ``Theta2`` within
``[theta2_min, theta2_max]``. It only protects the flight if the loop is stable wherever it
lets the adaptation go: with the gains frozen at any point of the box, the discrete closed loop
of the law with the scenario's actuator, sensor delays and control rate must be stable. The
loop is affine in the gains at the elevator (``u = Theta2 u_ndi + Theta1 . x``), so the
corners are where to look first; :func:`check_box` flies none of them, it takes the spectral
radius of each corner's closed-loop matrix.

The loop is the one the vehicle flies, linearised as :mod:`hfv_control.sim.analysis`
linearises it in its discrete domain (the observer in its boundary layer, the limits off), on
the law's own model of the airframe (``A0``, ``B0``): the law does not know the truth's
inertia, so a box is judged by what the law knows. It is written here with numpy alone because
every flight's adaptive law checks its box when it is built (:class:`hfv_control.core.laws.Law`),
campaigns and short tool runs included, and python-control's import costs seconds;
``test/unit/test_projection.py`` checks it against the analysis's python-control loop. The
reference model drives nothing while the gains are frozen, so hedging and leakage do not enter it.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from hfv_kernels import K
from hfv_plant.actuator import Actuator
from hfv_plant.integrate import LinearRK4


class ProjectionWarning(UserWarning):
    """An adaptive law's projection box has a corner at which the frozen loop is unstable."""


class _Rows:
    """Signals as rows over the loop's states (allocated as they appear) and one input, the elevator
    command ``u`` (the last column), so the closed loop is read off once ``u``'s row is known."""

    def __init__(self, room: int):
        self.n = 0
        self.room = room
        self.next = np.zeros((room, room + 1))

    def states(self, count: int) -> tuple[np.ndarray, slice]:
        """``count`` new states: their rows and where their updates go in :attr:`next`."""
        sl = slice(self.n, self.n + count)
        self.n += count
        rows = np.zeros((count, self.room + 1))
        rows[np.arange(count), np.arange(sl.start, sl.stop)] = 1.0
        return rows, sl

    def u(self) -> np.ndarray:
        row = np.zeros(self.room + 1)
        row[self.room] = 1.0
        return row


def _delayed(f: _Rows, signal: np.ndarray, n: int) -> list[np.ndarray]:
    """``signal`` (rows) 1 .. ``n`` periods ago, through a shift register of ``n`` states per row:
    the list's ``j``-th item is the signal of ``j + 1`` periods ago."""
    width = signal.shape[0]
    line, sl = f.states(n * width)
    taps = [line[j * width:(j + 1) * width] for j in range(n)]
    for j in range(n):
        f.next[sl.start + j * width:sl.start + (j + 1) * width] = signal if j == 0 else taps[j - 1]
    return taps


def _servo(f: _Rows, command: np.ndarray, act: Actuator) -> np.ndarray:
    """The elevator ``act`` flies over the period for ``command`` (one row, already delayed by
    ``act``'s transport delay), its limits off: the command drives the servo's exact one-period map,
    the elevator flown is its position at the period's end (:func:`hfv_kernels.step.actuator_step`)."""
    if act.bandwidth <= 0.0:
        return command
    cfg = act.cfg
    ad = cfg[K.A_AD:K.A_AD + 4].reshape(2, 2)
    bd = cfg[K.A_BD:K.A_BD + 2]
    xi, sl = f.states(2)
    nxt = ad @ xi + np.outer(bd, command)
    f.next[sl] = nxt
    return nxt[0]


class FrozenLoop:
    """The discrete closed loop of an affine adaptive law, its gains frozen: ``matrix(theta1,
    theta2)`` is the one-period map of the loop's state with the command at 0.

    Args:
        p: the run's parameters (rate, substeps, the observer's, the sensors' delay).
        a0, b0: the law's model of the airframe, flown here as the vehicle.
        k: the inversion's gains (``hfv_kernels.step.G_*``); ``gain``: the dhat filter's.
        observer: the law's observer cfg (``O_*``), or None.
        plant_actuator, model_actuator: the scenario's actuator; the one the law assumes.
    """

    def __init__(self, p: Mapping[str, Any], a0: np.ndarray, b0: np.ndarray, k: np.ndarray, gain: float,
                 observer: np.ndarray | None, plant_actuator: Actuator, model_actuator: Actuator):
        h = plant_actuator.h
        n_x = int(p["sensor.delay_steps"])
        n_u = max(plant_actuator.delay, model_actuator.delay if observer is not None else 0)
        room = 3 + 3 * n_x + 9 + n_u + 4
        f = _Rows(room)
        x, x_sl = f.states(3)
        xs = _delayed(f, x, n_x)[-1] if n_x else x
        # one delay line for the command, tapped for the plant's actuator and the law's model
        u_taps = [f.u()[None]] + _delayed(f, f.u()[None], n_u)
        kx, kd, kdelta = k[K.G_X:K.G_X + 3], k[K.G_D:K.G_D + 3], k[K.G_DELTA:K.G_DELTA + 3]
        nu = kx @ xs
        if observer is not None:
            phi, eps = observer[K.O_PHI:K.O_PHI + 3], observer[K.O_EPS]
            standard = observer[K.O_FORM] == 0.0
            g_obs = (phi / eps)[:, None]  # -ups = (phi/eps) s in the boundary layer
            z, z_sl = f.states(3)
            dprev, dprev_sl = f.states(3)
            dl, dl_sl = f.states(3)
            dhat = g_obs * (xs - z) - (0.0 if standard else a0 @ xs)
            delta = (1.0 - gain) * dl + (gain / h) * (dhat - dprev)
            f.next[dprev_sl], f.next[dl_sl] = dhat, delta
            nu = nu + kd @ dhat + kdelta @ delta
            flown = _servo(f, u_taps[model_actuator.delay][0], model_actuator)
            f.next[z_sl] = z + h * (np.outer(b0, flown) + g_obs * (xs - z) + (a0 @ xs if standard else 0.0))
        rk4 = LinearRK4(a0, h, int(p["physics_substeps"]))
        elevator = _servo(f, u_taps[plant_actuator.delay][0], plant_actuator)
        f.next[x_sl] = rk4.phi_t.T @ x + np.outer(rk4.gamma_t.T @ b0, elevator)
        n = f.n
        #: the map without the command, how the command enters it, and the rows u is made of
        self.base, self.by_u = f.next[:n, :n], f.next[:n, room]
        self.nu, self.xs = nu[:n], xs[:, :n]

    def matrix(self, theta1: Sequence[float], theta2: float) -> np.ndarray:
        """The closed loop's one-period map with ``u = Theta2 nu + Theta1 . x_meas``."""
        u = theta2 * self.nu + np.asarray(theta1, float) @ self.xs
        return self.base + np.outer(self.by_u, u)

    def radius(self, theta1: Sequence[float], theta2: float) -> float:
        """The spectral radius of :meth:`matrix` (below 1: stable)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrix(theta1, theta2)))))


@dataclass(frozen=True)
class BoxCheck:
    """Every corner of a projection box and the frozen loop's spectral radius there."""

    #: (Theta1, Theta2) of each corner
    corners: tuple[tuple[tuple[float, ...], float], ...]
    radii: tuple[float, ...]

    @property
    def worst(self) -> tuple[tuple[float, ...], float, float]:
        """``(Theta1, Theta2, radius)`` of the corner with the largest spectral radius."""
        i = int(np.argmax(self.radii))
        return (*self.corners[i], self.radii[i])

    @property
    def stable(self) -> bool:
        return all(r < 1.0 for r in self.radii)

    def describe(self) -> str:
        """The worst corner in words: ``Theta1 = [...], Theta2 = ...: |z| = ...``."""
        t1, t2, r = self.worst
        return f"Theta1 = [{', '.join(f'{v:+.4g}' for v in t1)}], Theta2 = {t2:.4g}: |z| = {r:.6g}"


def check_box(loop: FrozenLoop, theta1_max: Iterable[float], theta2_bounds: tuple[float, float]) -> BoxCheck:
    """The frozen ``loop`` at the 16 corners of ``|Theta1_i| <= theta1_max[i]``, ``Theta2`` in
    ``theta2_bounds``."""
    corners = tuple((tuple(float(s * m) for s, m in zip(signs, theta1_max)), float(t2))
                    for signs in itertools.product((-1.0, 1.0), repeat=3) for t2 in theta2_bounds)
    return BoxCheck(corners, tuple(loop.radius(t1, t2) for t1, t2 in corners))
