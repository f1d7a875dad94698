"""The ahead-of-time build of the kernels (hfv_kernels.aot) against their JIT twins.

Every exported function is called on the arguments the package really gives it (recorded while
flying every law with actuator and sensor models through the offline and per-step paths), once
through the AOT build and once through numba's JIT, and every array it writes must agree bit
for bit. The build is what the nodes and offline flights use (``K.source``).
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from hfv_kernels import K, aot, step

pytestmark = [pytest.mark.skipif(aot.jit_asked_for(),
                                 reason="HFV_KERNELS=jit or NUMBA_DISABLE_JIT=1: no AOT build in use"),
              # ``calls`` flies every law once for the module: under pytest-xdist, on one worker
              pytest.mark.xdist_group("aot")]


def _bits(a):
    a = np.asarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


@pytest.fixture(scope="module")
def calls():
    """The first calls of every exported kernel while warm() flies every law."""
    from hfv_control.tools.warm import warm
    assert K.compiled is not None, "no AOT build of the kernels: run python -m hfv_control.tools.warm"
    got: dict[str, list] = {name: [] for name in aot.EXPORTS}
    saved = {name: getattr(K, name) for name in aot.EXPORTS}

    def recorder(name, fn):
        def call(*args):
            if len(got[name]) < 40:
                got[name].append(copy.deepcopy(args))
            return fn(*args)
        return call
    try:
        for name, fn in saved.items():
            setattr(K, name, recorder(name, fn))
        warm()
    finally:
        for name, fn in saved.items():
            setattr(K, name, fn)
    return got


def test_the_build_serves_the_steps():
    assert K.compiled is not None
    assert K.source.startswith("aot ")
    assert set(aot.EXPORTS) <= set(K.compiled.functions)
    assert K.fly_serial is K.compiled.functions["fly_serial"]
    assert K.D_SIZE == step.D_SIZE and K.RESULT_SIZE == step.RESULT_SIZE  # the build's own constants


@pytest.mark.parametrize("name", sorted(aot.EXPORTS))
def test_every_export_equals_its_jit_twin_bit_for_bit(calls, name):
    assert calls[name], f"{name} was never called while flying every law"
    for args in calls[name]:
        a, j = copy.deepcopy(args), copy.deepcopy(args)
        K.compiled.functions[name](*a)
        getattr(step, name)(*j)
        for pos, (x, y) in enumerate(zip(a, j)):
            if isinstance(x, np.ndarray):
                assert np.array_equal(_bits(x), _bits(y)), f"{name}: argument {pos} differs"


def test_bad_arguments_are_refused_with_the_kernel_and_argument_named():
    f = K.compiled.functions["dhat_rate_batch"]
    z = np.zeros((1, 3))
    with pytest.raises(TypeError, match=r"dhat_rate_batch\(\): argument 2 must be a 2-d float64 array"):
        f(0.5, 1e-3, z.astype(np.float32), z.copy(), z.copy())
    with pytest.raises(TypeError, match=r"argument 4 must be a 2-d float64 array"):
        f(0.5, 1e-3, z.copy(), z.copy(), np.zeros(3))
    with pytest.raises(TypeError, match=r"takes 5 arguments \(4 given\)"):
        f(0.5, 1e-3, z.copy(), z.copy())
    ro = z.copy()
    ro.flags.writeable = False
    with pytest.raises(TypeError, match=r"argument 2 is written to and must be a writeable array"):
        f(0.5, 1e-3, ro, z.copy(), z.copy())
    f(0.5, 1e-3, z.copy(), z.copy(), ro)  # dhat is only read
    sense = K.compiled.functions["sense_batch"]
    with pytest.raises(TypeError, match=r"sense_batch\(\): argument 3 must be an integer, got float"):
        sense(np.zeros(10), np.zeros((1, 5)), np.zeros(1, np.uint64), 1.5, z, np.zeros(1), z.copy(), np.zeros(1))


def test_the_one_run_loop_refuses_a_view_it_would_misread(calls):
    """Its float arrays are declared C-contiguous (faster to index): a strided view is refused."""
    args = list(copy.deepcopy(calls["fly_serial"][0]))
    runs = args[2]
    args[2] = np.repeat(runs, 2, axis=1)[:, ::2]
    assert np.array_equal(args[2], runs) and not args[2].flags.c_contiguous
    with pytest.raises(TypeError, match=r"fly_serial\(\): argument 2 must be a C-contiguous array"):
        K.compiled.functions["fly_serial"](*args)


def test_a_view_is_read_with_its_strides():
    """Layouts are declared 'A': a strided view gives what its contiguous copy gives."""
    rng = np.random.default_rng(3)
    k, x, r, dh, de = (rng.normal(size=12), rng.normal(size=(5, 6))[:, ::2], rng.normal(size=(5, 3)),
                       rng.normal(size=(5, 3)), rng.normal(size=(5, 3)))
    assert not x.flags.c_contiguous
    out, ref = np.empty(5), np.empty(5)
    K.compiled.functions["affine_batch"](k, x, r, dh, de, out)
    step.affine_batch(k, np.ascontiguousarray(x), r, dh, de, ref)
    assert np.array_equal(out, ref)


def test_a_changed_source_is_a_different_build(tmp_path, monkeypatch):
    fp = aot.fingerprint("0.68.1")
    changed = tmp_path / "step.py"
    changed.write_text(aot.SOURCE.read_text() + "\n# a comment\n")
    monkeypatch.setattr(aot, "SOURCE", changed)
    assert aot.fingerprint("0.68.1") != fp
    assert aot.fingerprint("0.68.2") != aot.fingerprint("0.68.1")


def test_the_jit_can_be_asked_for(monkeypatch):
    monkeypatch.setenv("HFV_KERNELS", "jit")
    assert aot.load() is None
    monkeypatch.delenv("HFV_KERNELS")
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    assert aot.load() is None
    monkeypatch.delenv("NUMBA_DISABLE_JIT")
    assert aot.load() is not None
