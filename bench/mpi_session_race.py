"""Concurrent OpenMPI starts with the harness's environment: how many fail MPI_Init, with and without a
session directory of their own (adapters/mpi.py, private_session).

Isolated singletons share /tmp/ompi.<host>.<uid>/jf.0/1; one that ends removes it while another creates
it. Measured on the 2-core build machine (2026-12-17, other work sharing it, LAMMPS 29 Sep 2021): shared
5 failures in 360 starts (60 rounds of 6), private 0 in 360.

    python3 bench/mpi_session_race.py --rounds 60 --at-once 6 [--engine lmp]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time


def start(engine: str, private: bool) -> subprocess.Popen:
    """``engine -log none -h`` with the harness's MPI environment (and a session base of its own)."""
    from demxval.adapters.mpi import SESSION_BASE, mpi_env

    env = {**os.environ, **mpi_env()}
    if private:
        env[SESSION_BASE] = tempfile.mkdtemp(prefix="demxval-ompi-")
    time.sleep(random.random() / 10)
    proc = subprocess.Popen([engine, "-log", "none", "-h"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, env=env, text=True)
    proc.base = env.get(SESSION_BASE)
    return proc


def failures(engine: str, rounds: int, at_once: int, private: bool) -> int:
    """Starts that failed MPI_Init on a mkdir, over ``rounds`` of ``at_once`` concurrent starts."""
    import shutil

    failed = 0
    for _ in range(rounds):
        procs = [start(engine, private) for _ in range(at_once)]
        for p in procs:
            _, err = p.communicate()
            failed += p.returncode != 0 and "mkdir" in err
            if p.base:
                shutil.rmtree(p.base, ignore_errors=True)
    return failed


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=60)
    p.add_argument("--at-once", type=int, default=6)
    p.add_argument("--engine", default="lmp")
    a = p.parse_args(argv)
    n = a.rounds * a.at_once
    for private in (False, True):
        print(f"{'private' if private else 'shared '} session directories: "
              f"{failures(a.engine, a.rounds, a.at_once, private)} of {n} starts failed MPI_Init (mkdir)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
