"""Run every benchmark in bench/ and write bench/REPORT.md (``make bench``).

Each ``bench/<name>.py`` with a ``main()`` is imported and run in this process,
its printed figures captured (and echoed). A bench that cannot be imported
(e.g. ``ros_loop.py`` without a ROS install) is skipped with a note; one that
raises is reported as failed. The report lists the machine, then each bench's
output verbatim. Benches print ratios measured side by side in one run: these
machines are noisy, absolute times are only indicative.

Usage: python bench/run_all.py [--only NAME[,NAME]] [--report PATH]
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import importlib.util
import io
import os
import platform
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Run first (cheap) to last (longest); anything else found afterwards, by name.
ORDER = ("offline_sim", "core_vs_python_control", "montecarlo", "ros_loop", "realtime")
#: The last commit with the pure-numpy core: what the compiled step is compared with (node
#: start-up, the ROS loop), checked out in a temporary git worktree by those benches.
BASELINE = "59cb11e"
#: Arguments of the benches that compare against another commit.
ARGS = {"ros_loop": ["--ref", BASELINE], "startup": ["--ref", BASELINE]}


class Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, s):
        for st in self.streams:
            st.write(s)
        return len(s)

    def flush(self):
        for st in self.streams:
            st.flush()


def discover() -> list[str]:
    names = [p.stem for p in HERE.glob("*.py") if p.stem != "run_all" and not p.stem.startswith("_")]
    known = [n for n in ORDER if n in names]
    return known + sorted(n for n in names if n not in known)


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def machine() -> list[str]:
    import numpy

    lines = [f"- date: {_dt.datetime.now().isoformat(timespec='seconds')}",
             f"- machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}",
             f"- python {platform.python_version()}, numpy {numpy.__version__}"]
    try:
        import scipy
        lines[-1] += f", scipy {scipy.__version__}"
    except ImportError:
        pass
    for mod in ("numba", "control", "distributed"):
        try:
            m = __import__(mod)
            lines[-1] += f", {mod} {m.__version__}"
        except ImportError:
            lines[-1] += f", {mod} not installed"
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            lines.append(f"- load average at start: {' '.join(f.read().split()[:3])}")
    except OSError:
        pass
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench/run_all.py")
    ap.add_argument("--only", help="comma-separated bench names (default: all in bench/)")
    ap.add_argument("--report", default=str(HERE / "REPORT.md"))
    args = ap.parse_args(argv)
    names = discover()
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        missing = [n for n in wanted if n not in names]
        if missing:
            print(f"run_all: no bench named {', '.join(missing)} in {HERE}", file=sys.stderr)
            return 2
        names = wanted
    sections = []
    failed = 0
    for name in names:
        print(f"== bench/{name}.py", flush=True)
        try:
            mod = load(name)
        except Exception as e:  # noqa: BLE001 - any import problem means: skip with a note
            note = f"skipped: cannot import ({type(e).__name__}: {e})"
            print(note, flush=True)
            sections.append((name, None, note, None))
            continue
        if not hasattr(mod, "main"):
            note = "skipped: has no main()"
            print(note)
            sections.append((name, None, note, None))
            continue
        buf = io.StringIO()
        t0 = time.perf_counter()
        status = "ok"
        with contextlib.redirect_stdout(Tee(sys.stdout, buf)):
            try:
                rc = mod.main(list(ARGS.get(name, [])))
                if rc not in (0, None):
                    status = f"exit status {rc}"
                    failed += 1
            except SystemExit as e:
                if e.code not in (0, None):
                    status = f"exit status {e.code}"
                    failed += 1
            except Exception:  # noqa: BLE001
                status = "failed"
                failed += 1
                print(traceback.format_exc())
        sections.append((name, buf.getvalue(), status, time.perf_counter() - t0))
        print(flush=True)

    out = ["# Benchmarks", "",
           "Written by `make bench` (`bench/run_all.py`). Each bench measures its figures side by side in one",
           "process and prints them as ratios; absolute times on these shared machines are indicative only.", "",
           *machine(), ""]
    for name, text, status, el in sections:
        out.append(f"## bench/{name}.py")
        out.append("")
        if text is None:
            out += [status, ""]
            continue
        out.append(f"{status}, {el:.1f} s")
        out += ["", "```", text.rstrip(), "```", ""]
    Path(args.report).write_text("\n".join(out), encoding="utf-8")
    print(f"wrote {args.report}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
