"""Benchmark (not a test): an unchanged second ``demxval report`` into the same run store, against
the first's wall time.

    python bench/bench_reuse.py [--store DIR] [--suite quick] [--keep] [-- extra report flags]

The first report runs the study's engines (the default "quick" study: about 4-5 minutes of engine
time on two cores) into ``--store`` (default: a fresh folder under /tmp); the second, with the same
arguments, should reuse every run: its wall time is the harness reading the store back and writing
the report. Issue 17's target: the second within 5 % of the first (it measured 13.2 s after
224.6 s, 5.9 %). Both are ``python -m demxval.cli report`` processes timed from outside, with their
CPU time (on a shared machine the wall time also holds the waits for a core); run it with
``nice`` on a shared machine. The store is removed afterwards unless ``--keep`` or ``--store``.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def report(store: Path, out: Path, suite: str, extra: list[str]) -> tuple[float, float, int, str]:
    """(wall [s], CPU [s], exit status, last lines of stderr) of one ``demxval report``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "demxval.cli", "report", "--suite", suite, "--store", str(store),
                           "--out", str(out), "--yes", *extra], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.returncode, "\n".join(proc.stderr.strip().splitlines()[-4:])


def reused_counts(text: str) -> str:
    """The progress display's summary of runs done and reused, as far as it says."""
    found = re.findall(r"(\d+) reused", text)
    return f"{found[-1]} reused" if found else "see the report"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, default=None, help="run store (default: a fresh folder under /tmp)")
    ap.add_argument("--suite", default="quick")
    ap.add_argument("--keep", action="store_true", help="keep the store and the reports")
    ap.add_argument("extra", nargs="*", help="more flags for demxval report (after --)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="demxval-bench-reuse-"))
    store = args.store or tmp / "store"
    try:
        first = report(store, tmp / "report-1", args.suite, args.extra)
        second = report(store, tmp / "report-2", args.suite, args.extra)
    finally:
        if not (args.keep or args.store):
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"python {sys.version.split()[0]} on {os.cpu_count()} core(s), load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}; suite {args.suite}, store {store}")
    for name, (wall, cpu, code, tail) in (("first report", first), ("second report (unchanged)", second)):
        print(f"{name:28s} wall {wall:8.1f} s   CPU {cpu:8.1f} s   exit {code}   {reused_counts(tail)}")
    print(f"second / first: wall {second[0] / first[0]:.1%}, CPU {second[1] / max(first[1], 1e-9):.1%} "
          "(target: wall within 5 %)")
    print("last lines of the second report's stderr:\n" + second[3])
    return 0


if __name__ == "__main__":
    sys.exit(main())
