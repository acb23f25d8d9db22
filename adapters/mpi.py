"""The environment of every OpenMPI program the harness starts: LIGGGHTS and LAMMPS runs and their
version probes, on one core or several. Set here and nowhere else.

Debian's LIGGGHTS and LAMMPS are OpenMPI 4.1 programs. Started alone (a singleton), OpenMPI forks an
``orted`` that listens on every address (0.0.0.0 and [::]), and the TCP transport of the engine
itself listens on 0.0.0.0:1024 and up, for the whole run: measured with ``ss -ltnp`` during
``lmp -log none -h``. ``ess_singleton_isolated`` starts no ``orted``, ``btl = self,vader`` leaves
only the in-process and shared-memory transports (no TCP), and ``pml = ob1`` the classic layer (no
UCX: it also halves the start-up, 0.35 s -> 0.17 s for ``lmp -h``); the banners and the numbers are
unchanged. Under ``mpirun`` (several ranks) the out-of-band and TCP transports are restricted to
the loopback interface. Every start also gets a session directory of its own
(:func:`private_session`): isolated singletons otherwise share one and race on it. OpenMPI's ``mpirun`` still binds its out-of-band listener to every
address (by design: ``oob_tcp_if_include`` chooses where it connects, not where it listens), so a
run on several ranks has one such listener while it lasts; tests/test_sockets.py records it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator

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


#: OpenMPI's variable for where a start keeps its session directory (default: /tmp)
SESSION_BASE = "OMPI_MCA_orte_tmpdir_base"


@contextlib.contextmanager
def private_session(env: dict[str, str]) -> Iterator[dict[str, str]]:
    """``env`` with a session-directory base of its own if it is an OpenMPI start's (it sets
    ``OMPI_MCA_*``), a fresh folder removed when the block ends; any other ``env`` as it is.

    Isolated singletons all belong to job family 0, so every one on a host keeps its session in
    ``/tmp/ompi.<host>.<uid>/jf.0/1``: one that ends removes the folder while another is creating
    it, and the other's MPI_Init fails ("A call to mkdir was unable to create the desired
    directory ... jf.0/1", exit code 1). Measured with six ``lmp -h`` at once (bench/mpi_session_race.py):
    5 starts in 360 failed so; with a base of its own per start, 0 in 360, and OpenMPI left the base
    empty. A harness killed -9 leaves its runs' (empty) bases in the temporary folder.
    """
    if not any(k.startswith("OMPI_MCA_") for k in env):
        yield env
        return
    base = tempfile.mkdtemp(prefix="demxval-ompi-")
    try:
        yield {**env, SESSION_BASE: base}
    finally:
        shutil.rmtree(base, ignore_errors=True)
