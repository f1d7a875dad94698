"""The truth's fixed-step RK4 with zero-order-hold input (docs/design.md section 3, step 5), as
the exact linear map of its steps."""
from __future__ import annotations

import numpy as np


class LinearRK4:
    """RK4 on ``xdot = A x + w`` (``w = B u + d`` held), as two precomputed matrices.

    For a linear system each RK4 step is exactly the map ``x -> Phi x + Gamma w``
    with ``Phi = I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24`` and
    ``Gamma = h (I + hA/2 + (hA)^2/6 + (hA)^3/24)``; composing ``substeps`` of
    them gives the numbers of the four stages of each substep evaluated one after
    another to rounding, at a fraction of the cost (test/unit/test_integrate.py
    checks it against the spec reference's generic RK4). Works on batches ``x, w``
    of shape (..., 3) sharing one ``A``, or, when ``a`` is a stack (N, 3, 3) of
    per-run matrices, on ``x, w`` of shape (N, 3) with run ``i`` stepped by its own
    matrices (:meth:`step`, the compiled map).
    """

    def __init__(self, a: np.ndarray, h: float, substeps: int):
        a = np.asarray(a, dtype=float)
        n = a.shape[-1]
        hs = h / substeps
        m = hs * a
        eye = np.eye(n)
        m2 = m @ m
        m3 = m2 @ m
        phi1 = eye + m + m2 / 2.0 + m3 / 6.0 + m3 @ m / 24.0
        gam1 = hs * (eye + m / 2.0 + m2 / 6.0 + m3 / 24.0)
        phi, gam = np.broadcast_to(eye, a.shape), np.zeros(a.shape)
        for _ in range(substeps):
            phi, gam = phi1 @ phi, phi1 @ gam + gam1
        self.phi_t = np.ascontiguousarray(np.swapaxes(phi, -1, -2))
        self.gamma_t = np.ascontiguousarray(np.swapaxes(gam, -1, -2))
        #: True when ``a`` was a stack (N, n, n): one matrix per run.
        self.batched = a.ndim == 3

    def step(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``x Phi^T + w Gamma^T`` for a batch ``x``, ``w`` (N, 3): the compiled map the plant uses."""
        from hfv_kernels import K as kernels, rows
        one = np.ndim(x) == 1
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        w = rows(w, x.shape)
        n = x.shape[0]
        phi_t = self.phi_t if self.batched else np.broadcast_to(self.phi_t, (n, 3, 3))
        gamma_t = self.gamma_t if self.batched else np.broadcast_to(self.gamma_t, (n, 3, 3))
        out = np.empty_like(x)
        kernels.linear_map_batch(phi_t, gamma_t, x, w, out)
        return out[0] if one else out
