"""Benchmark (not a test): the wall time of ``demxval validate`` on a small library scene and on a
500-member family over a 2,000- and a 20,000-particle scene, for this checkout and, given
``--before PYTHON`` (an interpreter that imports another checkout, e.g. main's), for that one too,
side by side.

    python bench/bench_validate.py [--before /usr/bin/python3] [--members 500] [--sizes 2000,20000]
                                   [--repeat 3] [--skip-before-above 2000]

Each measurement is a fresh ``python -m demxval.cli validate ...`` process (imports included, as a
user runs it), timed from outside; the best of ``--repeat`` is shown, with the process's CPU time
(user + system: on a shared machine the wall time also holds the waits for a core). The family
(``bench-friction``) varies ``contact.friction`` over a cubic lattice of glass beads (R = 0.5 mm,
no contacts at t = 0) written out as explicit particles. Issue 17's targets: under 0.5 s for the
small scene, under 10 s for 500 members over 20,000 particles.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMALL = "pair-elastic"


def family_toml(particles: int, members: int) -> str:
    """A family of ``members`` scenes over a lattice of ``particles`` beads, varying the friction."""
    side, r = math.ceil(particles ** (1 / 3)), 0.5e-3
    a = 2.2 * r
    box = side * a
    lines = ["[family]", 'name = "bench-friction"', "[[family.vary]]", 'field = "contact.friction"',
             f"range = {{ start = 0.1, stop = 0.6, num = {members} }}", "", "[meta]", 'name = "bench-lattice"', "",
             "[domain]", "lo = [0.0, 0.0, 0.0]", f"hi = [{box!r}, {box!r}, {box!r}]", "", "[[materials]]",
             'name = "glass"', 'youngs_modulus = "65 GPa"', "poisson_ratio = 0.25", 'density = "2500 kg/m^3"', ""]
    cells = ((i, j, k) for i in range(side) for j in range(side) for k in range(side))
    for _, cell in zip(range(particles), cells):
        x, y, z = ((c + 0.5) * a for c in cell)
        lines += ["[[particles]]", f"position = [{x!r}, {y!r}, {z!r}]", f"radius = {r!r}",
                  "velocity = [0.0, -0.01, 0.0]", 'material = "glass"']
    lines += ["", "[contact]", "friction = 0.3", "", "[timestep]", "fraction = 0.1", 'of = "rayleigh"', "",
              "[run]", 'duration = "1 ms"', "", "[[probes]]", 'kind = "particles"', 'fields = ["position"]',
              "every = 1000"]
    return "\n".join(lines) + "\n"


def timed(python: str, target: str, cwd: Path) -> tuple[float, float, str]:
    """(wall [s], CPU [s], what it said) of one ``demxval validate target`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([python, "-m", "demxval.cli", "validate", target], cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines = (out.stdout or out.stderr).splitlines()
    said = "ok" if out.returncode == 0 else f"exit {out.returncode}: " + (out.stderr.strip().splitlines() or ["?"])[-1]
    return wall, cpu, f"{said} ({sum(': ok  name=' in ln for ln in lines)} scene(s))"


def best(python: str, target: str, cwd: Path, repeat: int) -> tuple[float, float, str]:
    runs = [timed(python, target, cwd) for _ in range(repeat)]
    return min(runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=None, help="an interpreter importing the checkout to compare with (main)")
    ap.add_argument("--members", type=int, default=500)
    ap.add_argument("--sizes", default="2000,20000", help="particles of the family's scenes, comma-separated")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the small scene (the best is shown)")
    ap.add_argument("--skip-before-above", type=int, default=10**9,
                    help="do not time --before on families of more particles than this (minutes each)")
    args = ap.parse_args(argv)
    pythons = [("after", sys.executable)] + ([("before", args.before)] if args.before else [])
    rows = []
    with tempfile.TemporaryDirectory(prefix="demxval-bench-validate-") as tmp:
        cwd = Path(tmp)
        rows.append((f"validate {SMALL}", {name: best(py, SMALL, cwd, args.repeat) for name, py in pythons}))
        for n in (int(s) for s in args.sizes.split(",")):
            path = cwd / f"family-{n}.toml"
            path.write_text(family_toml(n, args.members))
            row = {}
            for name, py in pythons:
                if name == "before" and n > args.skip_before_above:
                    continue
                row[name] = timed(py, str(path), cwd)
            rows.append((f"validate {args.members} members x {n} particles", row))
    print(f"python {sys.version.split()[0]} on {os.cpu_count()} core(s), load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(f"{'':44s} {'before: wall / CPU [s]':>26s} {'after: wall / CPU [s]':>26s}")
    for what, row in rows:
        cols = [f"{row[k][0]:9.2f} / {row[k][1]:7.2f}" if k in row else f"{'(not run)':>19s}" for k in ("before", "after")]
        print(f"{what:44s} {cols[0]:>26s} {cols[1]:>26s}")
        for k in ("before", "after"):
            if k in row:
                print(f"{'':46s}{k}: {row[k][2]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
