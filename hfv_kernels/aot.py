"""The per-step kernels compiled ahead of time: a node starts without importing numba.

A node calls :mod:`hfv_kernels.step` once a step and an offline flight once a run. Through numba's
JIT, the first call in every process costs importing numba and its typing and lowering registries
(about 1.2 s here, half of a node's start-up), even when the machine code comes from the cache.
:func:`build` compiles the same functions of the same source (``step.py``) with numba's AOT
compiler (``numba.pycc``) into an extension module that needs numpy only; :func:`load` finds it.
``hfv_kernels.K`` then gives these functions and falls back to the JIT for the rest (the threaded
campaign, ``fly_parallel``: numba's AOT has no threads) or when there is no up-to-date build.

- **Same numbers.** The code is generated from the same numba IR for this machine's CPU, without
  fast-math, so every operation is the same IEEE operation and the libm calls are the same;
  ``test/unit/test_aot.py`` checks every export against its JIT twin bit for bit.
- **Up to date or unused.** The module's name carries a hash of ``step.py``, this file, the
  versions of numba, llvmlite and numpy, the Python ABI and this machine's CPU (model and
  flags), so a change to the maths, the toolchain or the machine never meets an old build: it
  is simply not found.
- **Checked arguments.** AOT functions convert their arguments without checking them (a float32
  array crashes the process), so each export is wrapped in a check of its arrays' dtype and
  dimensions, and that the arrays it writes are writeable, which raises ``TypeError`` naming the
  kernel and the argument. Layouts are declared ``A`` (any strides), so a view is read correctly;
  the one-run loop's float arrays are declared C-contiguous (and checked so: a view is refused,
  not misread), since its every read of a configuration would otherwise scale a runtime stride,
  which made the loop slower than the JIT's (the flights' packing makes them contiguous).
- **Where.** Next to this file when that is writable (a source tree, a venv), else in
  ``$XDG_CACHE_HOME/hfv_kernels`` (``~/.cache/hfv_kernels``). ``python -m hfv_control.tools.warm``
  builds it (``make venv`` and the test session run it); without a C compiler and the Python
  headers the build fails with a warning and everything runs through the JIT.
- ``HFV_KERNELS=jit`` (or numba's own ``NUMBA_DISABLE_JIT=1``) ignores any build.

numba marks ``numba.pycc`` as pending deprecation; the version is pinned (requirements.txt), and
if a later numba drops it the build fails and the JIT path is what remains.
"""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
import sysconfig
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "step.py"

#: Argument kinds: ``f`` float64, ``i`` int64, ``b`` bool, ``aN`` a float64 array of N dimensions
#: that the kernel reads, ``wN`` one it writes (states, outputs), ``u1`` a 1-d uint64 array; a
#: trailing ``c``: C-contiguous. Every export returns nothing (its results go into its ``w`` arrays).
EXPORTS: dict[str, str] = {
    "disturbance": "a1 f w1",
    "linear_map_batch": "a3 a3 a2 a2 w2",
    "plant_step_batch": "a3 a3 a2 a2 a1 a2 w2",
    "outputs_batch": "a3 a2 f f a2 a1 a2 w2",
    "actuator_batch": "a1 a1 a1 w1",
    "actuator_step_batch": "a1 w2 a1 w1",
    "actuator_state_sizes": "a2 w1",
    "sense_batch": "a1 w2 u1 i a2 a1 w2 w1",
    "sensor_state_sizes": "a2 w1",
    "track_series": "a1 a1 f f f w1 w1",
    "observer_estimate_batch": "a1 a2 w2 a2 w2",
    "observer_update_batch": "a1 w2 a2 a2 a1",
    "dhat_rate_batch": "f f w2 w2 a2",
    "affine_batch": "a1 a2 a2 a2 a2 w1",
    "mrac_control_batch": "a2 a1 a2 a1 w1",
    "mrac_update_batch": "a1 w2 w1 w2 a2 a1 a1 a2",
    "mrac_hedge_batch": "a1 w2 a1 a1",
    "indi_step_batch": "a1 f f w2 a2 a2 a2 a2 a1 a1 b w1",
    "scratch_sizes": "a2 a1 w1",
    "fly_serial": "a1c a3c a2c u1 a1c w3c w2c w2c",
}


def fingerprint(numba_version: str) -> str:
    """What a build is valid for: the kernels' source, these export declarations, the versions of
    numba, llvmlite and numpy, the Python ABI and the CPU it was built for (12 hex digits).
    Computed without importing numba."""
    from importlib import metadata
    h = hashlib.sha256()
    for path in (SOURCE, Path(__file__).resolve()):
        h.update(path.read_bytes())
    h.update(numba_version.encode())
    for dist in ("llvmlite", "numpy"):
        try:
            h.update(metadata.version(dist).encode())
        except metadata.PackageNotFoundError:
            pass
    h.update(sysconfig.get_config_var("EXT_SUFFIX").encode())
    h.update(_cpu().encode())
    return h.hexdigest()[:12]


def _cpu() -> str:
    """The CPU a ``target_cpu='host'`` build is for: its model and feature flags."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        import platform
        return platform.machine() + platform.processor()
    keep = [ln for ln in lines if ln.split(":")[0].strip() in ("model name", "flags", "Features", "CPU part")]
    return "\n".join(dict.fromkeys(keep))  # one of each: every core says the same


def installed_numba() -> str | None:
    """numba's version from its installed metadata (no import), or None."""
    from importlib import metadata
    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:
        return None


def directories() -> list[Path]:
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hfv_kernels"
    return [HERE, cache]


def module_name(fp: str) -> str:
    return f"_aot_{fp}"


def _ndim(kind: str) -> int:
    return int(kind[1:].rstrip("c"))


def _numba_type(kind: str):
    from numba import types
    if kind == "f":
        return types.float64
    if kind == "i":
        return types.int64
    if kind == "b":
        return types.boolean
    if kind == "u1":
        return types.Array(types.uint64, 1, "A")
    if kind[0] in "aw":
        return types.Array(types.float64, _ndim(kind), "C" if kind.endswith("c") else "A")
    raise ValueError(f"unknown argument kind {kind!r}")


def build(verbose: bool = False, into: Path | None = None) -> Path:
    """Compile :data:`EXPORTS` into the first writable directory of :func:`directories` (or
    ``into``); returns the module's path (an up-to-date build is kept as it is). Raises on failure."""
    import warnings

    targets = [Path(into)] if into is not None else directories()
    version = installed_numba()
    if version is not None:  # up to date: no need to import numba
        for d in targets:
            found = _find(d, module_name(fingerprint(version)))
            if found is not None:
                return found
    import numba
    from numba import types

    fp = fingerprint(numba.__version__)
    name = module_name(fp)
    from hfv_kernels import step
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", numba.NumbaPendingDeprecationWarning)
        from numba.pycc import CC
    last: Exception | None = None
    for d in targets:
        try:
            d.mkdir(parents=True, exist_ok=True)
            if not os.access(d, os.W_OK):
                continue
            cc = CC(name)
            cc.output_dir = str(d)
            cc.target_cpu = "host"  # the JIT's target too: same instructions, same numbers
            cc.use_nrt = False  # no export allocates; the JIT's are compiled so too (step.py)
            cc.verbose = verbose
            for fn, kinds in EXPORTS.items():
                sig = types.void(*(_numba_type(k) for k in kinds.split()))
                cc.export(fn, sig)(getattr(step, fn).py_func)
            cc.compile()
            constants = {k: v for k, v in vars(step).items()
                         if k.isupper() and type(v) in (int, float)}
            ext = sysconfig.get_config_var("EXT_SUFFIX")
            (d / f"{name}.json").write_text(json.dumps({"fingerprint": fp, "numba": numba.__version__, "ext": ext,
                                                        "constants": constants, "exports": EXPORTS}))
            _retire(d, name, numba.__version__, ext)
            found = _find(d, name)
            if found is None:
                raise RuntimeError(f"numba.pycc wrote no {name} module into {d}")
            return found
        except Exception as e:  # noqa: BLE001 - try the next directory, then report the last failure
            last = e
    raise RuntimeError(f"building the AOT kernels failed: {type(last).__name__}: {last}") from last


def _retire(d: Path, name: str, version: str, ext: str) -> None:
    """Remove the builds in ``d`` that ``name`` replaces: of another source, with the same numba and
    Python (another interpreter's or numba's builds sharing the directory stay)."""
    for meta in d.glob("_aot_*.json"):
        other = meta.name[:-len(".json")]
        if other == name:
            continue
        try:
            m = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
        if m.get("numba") == version and m.get("ext") == ext:
            (d / f"{other}{ext}").unlink(missing_ok=True)
            meta.unlink(missing_ok=True)


def _find(d: Path, name: str) -> Path | None:
    so = d / f"{name}{sysconfig.get_config_var('EXT_SUFFIX')}"
    return so if so.is_file() and (d / f"{name}.json").is_file() else None


class Compiled:
    """A loaded build: its checked functions and the layout constants of the source it came from."""

    def __init__(self, path: Path):
        name = path.name.split(".")[0]
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        spec = importlib.util.spec_from_file_location(name, path, loader=loader)
        assert spec is not None  # None only when no loader is given or found for the file
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        meta = json.loads((path.parent / f"{name}.json").read_text())
        self.path = path
        self.constants: dict = meta["constants"]
        self.functions = {fn: checked(fn, getattr(module, fn), kinds) for fn, kinds in meta["exports"].items()}


def checked(name: str, fn, kinds: str):
    """``fn`` behind a check of its array arguments (dtype, dimensions, writeable where written,
    C-contiguous where declared so) and integer arguments.

    The check runs once a step in the nodes, so it is kept to identity tests: numpy's native
    float64 and uint64 descriptors are singletons (a byte-swapped array is refused too)."""
    import numpy as np
    arrays = tuple((pos, np.dtype(np.uint64 if k[0] == "u" else np.float64), _ndim(k))
                   for pos, k in enumerate(kinds.split()) if k[0] in "auw")
    written = tuple(pos for pos, k in enumerate(kinds.split()) if k[0] == "w")
    contiguous = tuple(pos for pos, k in enumerate(kinds.split()) if k[0] in "auw" and k.endswith("c"))
    ints = tuple(pos for pos, k in enumerate(kinds.split()) if k == "i")
    nargs = len(kinds.split())
    ndarray, integer = np.ndarray, (int, np.integer)

    def problem(args) -> str | None:
        """What is wrong with ``args``, or None."""
        if len(args) != nargs:
            return f"{name}() takes {nargs} arguments ({len(args)} given)"
        for pos, dtype, ndim in arrays:
            a = args[pos]
            if type(a) is not ndarray or a.dtype is not dtype or a.ndim != ndim:
                return (f"{name}(): argument {pos} must be a {ndim}-d {dtype} array, got "
                        f"{type(a).__name__} {getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}")
        for pos in written:
            if not args[pos].flags.writeable:
                return f"{name}(): argument {pos} is written to and must be a writeable array"
        for pos in contiguous:
            if not args[pos].flags.c_contiguous:
                return f"{name}(): argument {pos} must be a C-contiguous array"
        for pos in ints:
            if not isinstance(args[pos], integer):
                return f"{name}(): argument {pos} must be an integer, got {type(args[pos]).__name__}"
        return None

    def call(*args):
        wrong = problem(args)
        if wrong is not None:
            raise TypeError(wrong)
        return fn(*args)
    call.__name__ = name
    call.__doc__ = f"{name} (AOT build, arguments checked): see hfv_kernels.step.{name}"
    return call


def jit_asked_for() -> bool:
    """``HFV_KERNELS=jit`` or numba's ``NUMBA_DISABLE_JIT=1``: no AOT build is used."""
    return (os.environ.get("HFV_KERNELS", "").lower() == "jit"
            or os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"))


def load() -> Compiled | None:
    """The up-to-date build, or None (none built, a stale one, or the JIT asked for)."""
    if jit_asked_for():
        return None
    version = installed_numba()
    if version is None:
        return None
    fp = fingerprint(version)
    for d in directories():
        found = _find(d, module_name(fp))
        if found is not None:
            try:
                return Compiled(found)
            except Exception as e:  # noqa: BLE001 - a broken build: the JIT still works
                print(f"hfv_kernels: ignoring the AOT build {found}: {type(e).__name__}: {e}", file=sys.stderr)
                return None
    return None
