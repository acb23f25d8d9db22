"""No port opens (issue 13, item 4): the machine's listening TCP sockets, sampled before, during and
after a run of each engine (version probes included) and of the Dask backend, show no new
listener on a non-loopback address owned by a process the run started.

Listeners are read from /proc/net/tcp and /proc/net/tcp6 and attributed to processes through
their file descriptors; the processes of a run are those whose environment carries this test's tag
(inherited by every child, daemonised ones too), so other users' engines on a shared machine are
told apart. A control runs ``lmp -h`` without the harness's MPI environment and must be caught.
"""

from __future__ import annotations

import os
import subprocess
import threading
import time
import uuid
from pathlib import Path

import pytest

from demxval.adapters import get_adapter
from demxval.runner import run_scenario
from demxval.scenarios import load_scenario
from demxval.matrix import Cell, run_matrix
from demxval.scenarios.transforms import at_fraction

TAG = "DEMXVAL_SOCKET_PROBE"
LOOPBACK_V4 = "0100007F"  # 127.0.0.1 as /proc/net/tcp writes it (little-endian hex)


def listeners() -> dict[str, tuple[str, int]]:
    """Socket inode -> (address, port) of every listening TCP socket of this network namespace."""
    out = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] == "0A":  # TCP_LISTEN
                addr, port = f[1].split(":")
                out[f[9]] = (addr, int(port, 16))
    return out


def loopback(addr: str) -> bool:
    """127.0.0.0/8, ::1, or ::ffff:127.x as /proc/net/tcp{,6} writes them."""
    if len(addr) == 8:
        return addr.endswith("7F")
    return addr == "00000000000000000000000001000000" or (addr[:24] == "0000000000000000FFFF0000"
                                                          and addr.endswith("7F"))


def tagged_sockets(tag: str) -> dict[str, int]:
    """Socket inode -> pid, for every process whose environment holds ``TAG=tag``."""
    needle, out = f"{TAG}={tag}".encode(), {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if needle not in open(f"/proc/{pid}/environ", "rb").read().split(b"\0"):
                continue
            for fd in os.listdir(f"/proc/{pid}/fd"):
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
                if link.startswith("socket:["):
                    out[link[8:-1]] = int(pid)
        except OSError:
            continue
    return out


class Sampler:
    """Listening sockets of the tagged processes, sampled every few ms on a thread, plus before/after."""

    def __init__(self, tag: str):
        self.tag, self.found, self.samples = tag, {}, 0
        self.before = self.after = None
        self._stop = threading.Event()

    def __enter__(self):
        self.before = set(listeners())
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.sample()
            time.sleep(0.003)

    def sample(self):
        tcp, mine = listeners(), tagged_sockets(self.tag)
        for inode, pid in mine.items():
            if inode in tcp:
                self.found[inode] = (pid, _comm(pid), *tcp[inode])
        self.samples += 1

    def __exit__(self, *exc):
        time.sleep(0.05)
        self._stop.set()
        self._thread.join()
        self.sample()
        self.after = set(listeners())

    @property
    def exposed(self) -> list[tuple]:
        """Listeners of the run's processes on a non-loopback address (pid, command, address, port)."""
        return sorted(v for v in self.found.values() if not loopback(v[2]))

    @property
    def left_behind(self) -> set[str]:
        """Listening sockets present after the run, not before, still held by a tagged process."""
        return (self.after - self.before) & set(tagged_sockets(self.tag))


def _comm(pid: int) -> str:
    try:
        return open(f"/proc/{pid}/comm").read().strip()
    except OSError:
        return "?"


@pytest.fixture
def tag(monkeypatch):
    value = uuid.uuid4().hex
    monkeypatch.setenv(TAG, value)
    return value


def check(sampler: Sampler) -> None:
    assert sampler.samples >= 3
    assert sampler.exposed == [], f"listening on a non-loopback address: {sampler.exposed}"
    assert not sampler.left_behind


# ----------------------------------------------------------------------------- the control
@pytest.mark.lammps
def test_the_sampler_sees_the_listeners_of_an_unconfigured_openmpi_start(lammps, tag, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMPI_MCA_")}
    with Sampler(tag) as s:
        subprocess.run([*lammps.argv, "-log", "none", "-h"], cwd=tmp_path, env=env, capture_output=True, timeout=60)
    assert s.exposed, "the detector did not see OpenMPI's singleton listeners: it could not catch a regression"


# ----------------------------------------------------------------------------- each engine
@pytest.mark.parametrize("engine", ["liggghts", "lammps", "yade", "kratos"])
def test_no_engine_run_or_version_probe_listens_outside_loopback(engine, request, tag, tmp_path):
    request.getfixturevalue(engine)  # skip (or fail under CI) if missing
    fraction = 1 / 25 if engine == "yade" else 1 / 200  # ~1 s runs: many samples while they last (kratos ~0.6 s)
    sc = at_fraction(load_scenario("pair-elastic"), fraction)
    with Sampler(tag) as s:
        info = get_adapter(engine).discover()  # the version probe (uncached)
        out = run_scenario(sc, engine, tmp_path / "store")
    assert info.available and out.ok, out.record.message
    check(s)


@pytest.mark.liggghts
@pytest.mark.lammps
def test_the_dask_backend_listens_on_loopback_only(liggghts, lammps, tag, tmp_path):
    cells = [Cell(at_fraction(load_scenario("pair-elastic"), 1 / 100), e) for e in ("liggghts", "lammps")]
    with Sampler(tag) as s:
        outs = run_matrix(cells, tmp_path / "store", 120, backend="dask", workers=2, quiet=True, max_cost=None)
    assert all(o.ok for o in outs), [o.record.message for o in outs]
    assert any(loopback(v[2]) for v in s.found.values()), "the Dask cluster's own listeners were not seen"
    check(s)


@pytest.mark.lammps
@pytest.mark.xfail(strict=True, reason="OpenMPI 4.1's mpirun binds its out-of-band listener to every address "
                                      "(oob_tcp_if_include restricts where it connects, not where it listens); "
                                      "a run on several ranks has that one listener while it lasts")
def test_a_run_on_several_ranks_listens_on_loopback_only(lammps, tag, tmp_path):
    sc = at_fraction(load_scenario("pair-elastic"), 1 / 200)
    with Sampler(tag) as s:
        out = run_scenario(sc, "lammps", tmp_path / "store", cores=2)
    assert out.ok, out.record.message
    assert all(cmd == "mpirun" for _pid, cmd, _a, _p in s.exposed)  # the engine ranks themselves do not listen
    check(s)


def test_every_openmpi_start_keeps_its_session_in_a_folder_of_its_own(lammps, tmp_path):
    """Isolated singletons share /tmp/ompi.<host>.<uid>/jf.0/1 and race on it (one start in ~360 failed
    MPI_Init with six at once): each run gets a private session base, removed when it ends."""
    import glob
    import tempfile

    from demxval.adapters.mpi import SESSION_BASE, mpi_env, private_session
    from demxval.runner import run_scenario
    from demxval.scenarios import load_scenario

    with private_session(mpi_env()) as env:
        base = env[SESSION_BASE]
        assert os.path.isdir(base) and base.startswith(tempfile.gettempdir())
    assert not os.path.exists(base)
    with private_session({"OMP_NUM_THREADS": "1"}) as other:
        assert SESSION_BASE not in other  # not an OpenMPI start: nothing added
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "demxval-ompi-*")))
    assert run_scenario(load_scenario("pair-elastic"), "lammps", tmp_path / "store").ok
    assert set(glob.glob(os.path.join(tempfile.gettempdir(), "demxval-ompi-*"))) <= before


def test_a_yade_run_leaves_no_temporary_folder(tmp_path, yade):
    """``import yade`` makes a ``/tmp/yade-XXXXXX`` folder whatever TMPDIR says and, unlike yade's launcher, never
    removes it: the runner names it on stdout and removes it at exit."""
    from demxval.runner import run_scenario
    from demxval.scenarios import load_scenario

    o = run_scenario(load_scenario("pair-elastic"), "yade", tmp_path / "store")
    assert o.ok, o.record.message
    log = (Path(o.record.workdir) / "stdout.log").read_text()
    folder = next(line.split(":", 1)[1].strip() for line in log.splitlines() if line.startswith("yade temporary folder"))
    assert os.path.basename(folder).startswith("yade-") and not os.path.exists(folder)
