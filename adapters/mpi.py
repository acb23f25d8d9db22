"""The environment of every OpenMPI program the harness starts: LIGGGHTS and LAMMPS runs and their
version probes, on one core or several. Set here and nowhere else.

Debian's LIGGGHTS and LAMMPS are OpenMPI 4.1 programs. Started alone (a singleton), OpenMPI forks an
``orted`` that listens on every address (0.0.0.0 and [::]), and the TCP transport of the engine
itself listens on 0.0.0.0:1024 and up, for the whole run: measured with ``ss -ltnp`` during
``lmp -log none -h``. ``ess_singleton_isolated`` starts no ``orted``, ``btl = self,vader`` leaves
only the in-process and shared-memory transports (no TCP), and ``pml = ob1`` the classic layer (no
UCX: it also halves the start-up, 0.35 s -> 0.17 s for ``lmp -h``); the banners and the numbers are
unchanged. Under ``mpirun`` (several ranks) the out-of-band and TCP transports are restricted to
the loopback interface. OpenMPI's ``mpirun`` still binds its out-of-band listener to every
address (by design: ``oob_tcp_if_include`` chooses where it connects, not where it listens), so a
run on several ranks has one such listener while it lasts; tests/test_sockets.py records it.
"""

from __future__ import annotations

import os

#: every start of an OpenMPI engine
BASE = {"OMPI_MCA_pml": "ob1", "OMPI_MCA_btl": "self,vader"}
#: a start without mpirun (one rank): no orted
SINGLETON = {"OMPI_MCA_ess_singleton_isolated": "1"}
#: a start under mpirun (several ranks): out-of-band and TCP traffic on the loopback interface only
LOOPBACK = {"OMPI_MCA_oob_tcp_if_include": "lo", "OMPI_MCA_btl_tcp_if_include": "lo"}


def mpi_env(ranks: int = 1) -> dict[str, str]:
    """The environment variables for an OpenMPI engine started on ``ranks`` ranks (1: no mpirun)."""
    if ranks <= 1:
        return {**BASE, **SINGLETON}
    env = {**BASE, **LOOPBACK}
    if hasattr(os, "geteuid") and os.geteuid() == 0:  # OpenMPI's mpirun refuses root unless told
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    return env
