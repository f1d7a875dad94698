"""The compiled step (:mod:`hfv_kernels.step`): the lowest layer, imported by hfv_plant and hfv_control.

``from hfv_kernels import K`` gives the kernels on first use rather than at import. Each function
comes from the ahead-of-time build of ``step.py`` when there is an up-to-date one
(:mod:`hfv_kernels.aot`: no numba import, so a node starts in what the numpy core took), else
from numba's JIT and its cache (importing numba and loading the cache take about a second and a
half, which a node spends in the background while it starts and is discovered:
``hfv_ros.spin.warm_in_background``). The threaded campaign (``fly_parallel``) is always
the JIT's. The layout constants come from the build when it serves, so they match its code.
"""


from math import isfinite as _isfinite

import numpy as np

_F8 = np.dtype(np.float64)


class _Kernels:
    """The kernels: an attribute is looked up once (the AOT build, the pure helpers below, then
    :mod:`hfv_kernels.step`) and then kept on this object, so later look-ups cost what a
    module's do."""

    def __init__(self):
        self._compiled = None
        self._searched = False

    @property
    def compiled(self):
        """The AOT build in use (:class:`hfv_kernels.aot.Compiled`), or None."""
        if not self._searched:
            from hfv_kernels import aot
            self._compiled = aot.load()
            self._searched = True
        return self._compiled

    @property
    def source(self) -> str:
        """Where the per-step functions come from: ``aot <path>`` or ``jit``."""
        return f"aot {self.compiled.path}" if self.compiled is not None else "jit"

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        c = self.compiled
        if c is not None and name in c.functions:
            value = c.functions[name]
        elif c is not None and name in c.constants:
            value = c.constants[name]
        elif name in _HELPERS:
            value = _HELPERS[name]
        else:
            from hfv_kernels import step
            value = getattr(step, name)
        setattr(self, name, value)
        return value


def as_cfg(values):
    """A configuration array for these kernels."""
    return np.ascontiguousarray(np.asarray(values, dtype=np.float64))


def _longest(sizes, cfgs) -> int:
    """The longest of the lengths ``sizes(cfgs, out)`` gives for a stack of configurations (or one)."""
    c = np.atleast_2d(as_cfg(cfgs))
    out = np.empty(c.shape[0])
    sizes(c, out)
    return int(out.max())


def actuator_state_size(cfg) -> int:
    """The length of an actuator's state for its configuration ``cfg`` (the longest, for a
    stack of them (N, A_SIZE)): :func:`hfv_kernels.step.actuator_state_len`."""
    return _longest(K.actuator_state_sizes, cfg)


def sensor_state_size(cfg) -> int:
    """The length of the sensors' state for their configuration ``cfg`` (the longest, for a
    stack of them (N, N_SIZE)): :func:`hfv_kernels.step.sensor_state_len`."""
    return _longest(K.sensor_state_sizes, cfg)


def work_size(runs, law) -> int:
    """The scratch a run of :func:`hfv_kernels.step.fly_one` needs, for the longest of a batch's
    ``runs`` (N, RUN_SIZE) flown with ``law`` (L_SIZE,): :func:`hfv_kernels.step.scratch_layout`."""
    law = as_cfg(law)
    return _longest(lambda c, out: K.scratch_sizes(c, law, out), runs)


_HELPERS = {"as_cfg": as_cfg, "actuator_state_size": actuator_state_size, "sensor_state_size": sensor_state_size,
            "work_size": work_size}

K = _Kernels()


def rows(a, shape):
    """``a`` as a C-contiguous float64 array of ``shape`` for a kernel to read: ``a`` itself when it
    already is one, a view of it when only a leading run axis of one is missing (one command for
    a batch of one: the per-step cases, no copy), else broadcast and copied."""
    if type(a) is np.ndarray and a.dtype is _F8 and a.flags.c_contiguous:
        if a.shape == shape:
            return a
        if len(shape) == a.ndim + 1 and shape[0] == 1 and shape[1:] == a.shape:
            return a.reshape(shape)
    return np.ascontiguousarray(np.broadcast_to(a, shape), dtype=float)


def finite(a) -> bool:
    """Every element of the small array ``a`` finite: what the nodes ask of each message, once a
    step, in a seventh of the time of ``np.all(np.isfinite(a))`` (its wrapper and temporary cost
    more than the test on three numbers)."""
    return all(map(_isfinite, np.asarray(a).flat))
