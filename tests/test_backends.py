"""Backends: serial, local pool and Dask (a real LocalCluster) give identical results; kill -9 of the
harness mid-matrix, then a rerun; cores accounted per run; bad input refused before any run; the
cost limit; the progress display."""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from runs_helpers import counting_engine, frames, launches, pair_cells

from demxval import backends
from demxval.backends import BackendError, check_backend_args, machine_cores, make_backend
from demxval.cli import main
from demxval.adapters import get_adapter
from demxval.cost import CostRefused, check_budget, estimate, format_estimate
from demxval.progress import MatrixProgress, Running, current_step, last_step_in
from demxval.store import COMPLETE, PARTIAL, RunStore
from demxval.matrix import run_matrix

TESTS = Path(__file__).parent


def complete_folders(store: Path) -> dict[Path, float]:
    """Finished good runs -> mtime of their completion marker."""
    return {p.parent: p.stat().st_mtime_ns for p in store.glob(f"*/*/{COMPLETE}") if PARTIAL not in p.parent.name}


# ----------------------------------------------------------------------------- same numbers everywhere
@pytest.mark.slow
@pytest.mark.liggghts
def test_serial_pool_and_dask_give_identical_results(liggghts, tmp_path):
    cells = pair_cells(3)
    serial = run_matrix(cells, tmp_path / "serial", 60, backend="serial", quiet=True)
    pool = run_matrix(cells, tmp_path / "pool", 60, backend="pool", workers=2, quiet=True)
    with make_backend("dask", workers=2) as dask:  # a LocalCluster, 2 worker processes
        assert dask.cluster is not None and len(dask.client.scheduler_info()["workers"]) == 2
        local = run_matrix(cells, tmp_path / "dask", 60, backend=dask, quiet=True)
        # the same cluster reached by its address, as a dask-jobqueue cluster would be
        remote = run_matrix(cells[:2], tmp_path / "dask-address", 60, scheduler=dask.client.scheduler.address,
                            quiet=True)
    ref = frames(serial)
    for outs, name in ((pool, "pool"), (local, "dask"), (remote, "dask")):
        assert [o.key for o in outs] == [o.key for o in serial][: len(outs)]
        assert all(not o.reused and o.provenance["backend"] == name for o in outs)
        for key, table in frames(outs).items():
            assert table.equals(ref[key]), f"{name}: run {key} differs from the serial run"
    assert current_step("liggghts", serial[0].folder) == serial[0].scenario.n_steps


# ----------------------------------------------------------------------------- kill -9
HARNESS = """
import sys
sys.path.insert(0, {tests!r})
from runs_helpers import pair_cells
from demxval.matrix import run_matrix

if __name__ == "__main__":
    run_matrix(pair_cells(4), sys.argv[1], 60, backend="pool", workers=2, quiet=True)
"""


def _kill_mid_matrix(store: Path, script: Path) -> tuple[list, int]:
    """Start the harness, kill -9 it once >= 2 runs are complete and >= 1 is in progress; returns
    its worker and engine processes as they were just before, and how many runs were complete then."""
    import psutil

    proc = subprocess.Popen([sys.executable, str(script), str(store)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < 60:
        done = len(complete_folders(store))
        if done >= 2 and list(store.glob(f"*/*{PARTIAL}*")):
            family = psutil.Process(proc.pid).children(recursive=True)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            return family, done
        time.sleep(0.005)
    pytest.fail(f"the matrix ended (code {proc.poll()}) before it could be killed in the middle")


@pytest.mark.slow
@pytest.mark.liggghts
def test_kill_9_mid_matrix_then_rerun_reuses_the_finished_and_reruns_the_rest(liggghts, tmp_path, monkeypatch):
    import psutil

    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    store, cells = tmp_path / "store", pair_cells(4)  # 8 runs
    script = tmp_path / "harness.py"
    script.write_text(HARNESS.format(tests=str(TESTS)))
    family, done = _kill_mid_matrix(store, script)
    _, alive = psutil.wait_procs(family, timeout=15)
    assert not alive, f"workers or engines outlived the harness: {alive}"
    finished = complete_folders(store)
    interrupted = list(store.glob(f"*/*{PARTIAL}*"))
    # the run in progress at the kill is left partial, or finished and committed in the orphan guard's poll
    # interval (0.5 s: a pair run is shorter) before its worker saw the harness gone; either way it is not lost
    assert 2 <= len(finished) < 8 and (interrupted or len(finished) > done)
    before = launches(counter)

    rerun = run_matrix(cells, store, 60, backend="serial", quiet=True)
    assert launches(counter) - before == 8 - len(finished), "exactly the unfinished runs rerun"
    assert sorted(o.folder for o in rerun if o.reused) == sorted(finished)
    assert all(complete_folders(store)[f] == mtime for f, mtime in finished.items()), "finished runs untouched"
    reference = run_matrix(cells, tmp_path / "uninterrupted", 60, backend="serial", quiet=True)
    ref = frames(reference)
    assert all(t.equals(ref[k]) for k, t in frames(rerun).items())
    assert {r.state for r in RunStore(store).entries()} == ({"complete", "interrupted"} if interrupted else {"complete"})
    assert bool(RunStore(store).prune(incomplete=True)) == bool(interrupted)
    assert {r.state for r in RunStore(store).entries()} == {"complete"}


# ----------------------------------------------------------------------------- cores
@pytest.mark.liggghts
def test_cores_per_run_are_accounted_and_given_to_the_engine(liggghts, tmp_path):
    if machine_cores() < 2:
        pytest.skip("needs 2 cores")
    cells = pair_cells(2, scenes=("pair-elastic",))
    outs = run_matrix(cells, tmp_path / "mpi", 60, backend="pool", cores_per_run=2, quiet=True)
    assert all(o.ok for o in outs)
    for o in outs:
        assert o.provenance["engine_argv"][:3] == ["mpirun", "-np", "2"] and o.provenance["cores"] == 2
        assert "MPI processor grid" in (o.folder / "log.liggghts").read_text()
    spans = sorted((o.provenance["start_unix"], o.provenance["end_unix"]) for o in outs)
    assert spans[0][1] <= spans[1][0], "two 2-core runs at once on a 2-core machine"
    one_rank = frames(run_matrix(cells, tmp_path / "serial", 60, backend="serial", quiet=True))
    # two beads, one contact: the ranks sum the same single force, so the numbers are the same
    assert all(t.equals(one_rank[k]) for k, t in frames(outs).items())


def test_bad_core_counts_are_refused():
    cores = machine_cores()
    for kwargs, message in [({"cores_per_run": 0}, "at least 1"), ({"workers": 0}, "at least 1"),
                            ({"cores_per_run": cores + 1}, "exceeds"), ({"workers": cores + 1}, "lower --workers"),
                            ({"name": "serial", "workers": 2}, "serial"), ({"name": "gpu"}, "unknown backend")]:
        with pytest.raises(BackendError, match=message):
            check_backend_args(**kwargs)
    for flag in ("--workers", "--cores-per-run"):
        with pytest.raises(SystemExit) as exc:
            main(["report", flag, "0"])
        assert exc.value.code == 2


@pytest.mark.liggghts
def test_scheduler_that_does_not_answer_is_a_clear_error_before_any_run(liggghts, tmp_path, monkeypatch, capsys):
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    monkeypatch.setattr(backends, "CONNECT_TIMEOUT", 1.0)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    t0 = time.monotonic()
    with pytest.raises(BackendError, match="did not answer"):
        run_matrix(pair_cells(1), tmp_path / "store", 60, scheduler=address, quiet=True)
    assert time.monotonic() - t0 < 30 and launches(counter) == 0
    assert not list((tmp_path / "store").glob("*/*"))
    code = main(["report", "--engines", "liggghts", "--store", str(tmp_path / "store"), "--out", str(tmp_path / "r"),
                 "--scheduler", address, "--quiet"])
    assert code == 2 and "did not answer" in capsys.readouterr().err and launches(counter) == 0


# ----------------------------------------------------------------------------- cost
def test_cost_estimate_from_particles_steps_and_rates():
    est = estimate([("liggghts", 2, 1000, 1)] * 4 + [("yade", 4096, 5000, 1)], slots=2)
    lig, yade = est.per_engine["liggghts"], est.per_engine["yade"]
    assert lig["runs"] == 4 and lig["steps"] == 4000 and lig["particle_steps"] == 8000
    assert lig["seconds"] == pytest.approx(4 * (get_adapter("liggghts").cost.startup + 2000 / get_adapter("liggghts").cost.rate))
    assert yade["seconds"] == pytest.approx(get_adapter("yade").cost.startup + 4096 * 5000 / get_adapter("yade").cost.rate)
    assert est.wall_seconds == pytest.approx(max(yade["seconds"], (lig["seconds"] + yade["seconds"]) / 2))
    text = format_estimate(est)
    assert "liggghts" in text and "particle-steps" in text and "estimated wall time" in text
    check_budget(est, None)
    check_budget(est, est.wall_seconds + 1)
    with pytest.raises(CostRefused, match="--max-cost"):
        check_budget(est, 1.0)
    check_budget(est, 1.0, yes=True)
    assert check_budget(est, 1.0, ask=lambda q: "run anyway" in q) is None


@pytest.mark.liggghts
def test_cost_limit_refuses_or_asks_before_any_run(liggghts, tmp_path, monkeypatch):
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    cells, store, asked = pair_cells(1), tmp_path / "store", []
    with pytest.raises(CostRefused):
        run_matrix(cells, store, 60, backend="serial", max_cost=1e-3, quiet=True)
    with pytest.raises(CostRefused):
        run_matrix(cells, store, 60, backend="serial", max_cost=1e-3, ask=lambda q: asked.append(q) or False,
                   quiet=True)
    assert len(asked) == 1 and launches(counter) == 0
    out = io.StringIO()
    run_matrix(cells, store, 60, backend="serial", max_cost=1e-3, ask=lambda q: True, stream=out)
    assert launches(counter) == 2 and "cost estimate (2 run(s) to do" in out.getvalue()
    run_matrix(cells, store, 60, backend="serial", max_cost=1e-3, quiet=True)  # nothing left to do: no cost


# ----------------------------------------------------------------------------- progress
class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_lines_and_terminal(tmp_path):
    run = Running("liggghts  pair-elastic", "liggghts", tmp_path / "liggghts" / f"pair-elastic-{'ab' * 10}", 100,
                  1.0, time.perf_counter())
    lines = io.StringIO()
    p = MatrixProgress(3, stream=lines, heartbeat=0.0, slots=2)
    partial = run.final.with_name(run.final.name + f"{PARTIAL}host-1-{time.time_ns()}")  # started after it
    partial.mkdir(parents=True)
    (partial / "probe0.dump").write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: TIMESTEP\n40\nITEM: NUM")
    assert p.mode == "lines"
    p.finished("k0", "reused one", ok=True, reused=True)
    p.submitted("k1", run)
    p.tick()
    p.finished("k2", "broken one failed", ok=False, reused=False)
    text = lines.getvalue()
    assert "running 1" in text and "step 40/100 (40%)" in text and "broken one failed" in text
    assert "reused one" not in text  # reused runs only with --verbose
    assert p.close().startswith("2/3 runs: 1 ok (1 reused")
    tty = FakeTerminal()
    q = MatrixProgress(2, stream=tty)
    q.submitted("k1", run)
    q.tick()
    q.finished("k1", "liggghts pair-elastic ok", ok=True, reused=False, wall=0.2)
    assert q.mode == "tty" and "\r\x1b[2K" in tty.getvalue() and "liggghts pair-elastic ok" in tty.getvalue()
    quiet = io.StringIO()
    r = MatrixProgress(2, stream=quiet, mode="quiet")
    r.finished("a", "fine", ok=True, reused=False)
    r.finished("b", "bad", ok=False, reused=False)
    r.close()
    assert "fine" not in quiet.getvalue() and "bad" in quiet.getvalue()


def test_step_counters_of_csv_and_dump(tmp_path):
    csv = tmp_path / "yade_particles.csv"
    csv.write_text("step,id,x\n0,0,1.0\n0,1,2.0\n10,0,1.5\n10,1,2.5\n20,0,1.")  # last line half-written
    assert last_step_in(csv) == 10
    dump = tmp_path / "probe0.dump"
    dump.write_text("ITEM: TIMESTEP\n0\n" + "x" * 200_000 + "\nITEM: TIMESTEP\n7\n" + "y" * 300_000)
    assert last_step_in(dump) == 7
    assert current_step("liggghts", tmp_path) in (7, 10)
    assert current_step("liggghts", tmp_path / "missing") is None


def test_time_left_counts_the_runs_waiting_for_cores(tmp_path):
    """Runs queued behind busy cores count in the estimate, scaled by what finished runs took."""
    p = MatrixProgress(4, stream=io.StringIO(), slots=2)
    for key in ("a", "b", "c"):
        p.queued(key, 10.0)
    assert p.remaining() == pytest.approx(15.0)  # 30 s of estimates on 2 slots
    now = time.perf_counter()
    p.submitted("a", Running("a", "liggghts", tmp_path / "a", 10, 10.0, now))
    p.finished("a", "a ok", ok=True, reused=False, wall=20.0)  # runs take twice their estimate
    assert p.remaining() == pytest.approx(20.0)  # b and c: 2 x 10 s each, on 2 slots


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_engine_dies_with_a_harness_killed_minus_9(tmp_path):
    """An engine runs in its own session; a harness killed by SIGKILL must not leave it running."""
    marker = f"{time.time_ns() % 10**6 + 10**6}"  # a sleep of ~1e6 s that no one else runs
    code = ("import sys; from pathlib import Path; from demxval.adapters.base import EngineInfo, Job, execute; "
            f"execute(Job('sleep', {{}}, ('{{engine}}', '{marker}')), EngineInfo('sleep', ('sleep',)), "
            f"Path(sys.argv[1]), timeout=600)")
    harness = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "run")])

    def engines():
        out = subprocess.run(["pgrep", "-f", f"^sleep {marker}$"], capture_output=True, text=True).stdout
        return out.split()

    deadline = time.monotonic() + 30
    while not engines() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert engines(), "the engine never started"
    harness.kill()
    harness.wait()
    deadline = time.monotonic() + 10
    while engines() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not engines()


# ----------------------------------------------------------------------------- a study's backend
@pytest.mark.liggghts
def test_a_studys_matrices_share_one_backend_started_only_when_runs_are_to_do(liggghts, tmp_path):
    from demxval.backends import SharedBackend

    store = tmp_path / "store"
    cells = pair_cells(2)
    with SharedBackend("pool", workers=2) as be:
        assert be.be is None and be.slots == 2  # nothing started before a matrix has runs to do
        first = run_matrix(cells[:2], store, 60, backend=be, quiet=True)
        pool = be.be
        second = run_matrix(cells[2:], store, 60, backend=be, quiet=True)
        assert pool is not None and be.be is pool and all(o.ok for o in first + second)
        assert {o.provenance["backend"] for o in first + second} == {"pool"}
    with SharedBackend("pool", workers=2) as grows:  # a one-run matrix first does not hold the study on one worker
        run_matrix(pair_cells(1, scenes=("plane-elastic",)), tmp_path / "store2", 60, backend=grows, quiet=True)
        assert grows.be.slots == 1
        run_matrix(pair_cells(3, scenes=("pair-damped",)), tmp_path / "store2", 60, backend=grows, quiet=True)
        assert grows.be.slots == 2
    with SharedBackend("pool", workers=2) as idle:  # everything reused: no worker is started
        again = run_matrix(cells, store, 60, backend=idle, quiet=True)
        assert all(o.reused for o in again) and idle.be is None


@pytest.mark.liggghts
def test_the_dispatcher_starts_the_longest_runs_first(liggghts, tmp_path):
    cells = pair_cells(3, scenes=("pair-elastic",))  # T_c/25, /50, /100: ever more steps
    outs = run_matrix(cells, tmp_path / "store", 60, backend="serial", quiet=True)
    started = sorted(outs, key=lambda o: o.provenance["start_unix"])
    assert [o.scenario.n_steps for o in started] == sorted((o.scenario.n_steps for o in outs), reverse=True)


def test_time_left_follows_the_steps_once_a_run_reports_them(tmp_path):
    """Issue 18: "2m00s elapsed, ~12.9s left" at 30 % of the steps (the estimate counted down). Once a run's dump
    says how far it is, its time left is its time so far times the steps left over the steps done."""
    p = MatrixProgress(1, stream=io.StringIO())
    run = Running("liggghts  slow", "liggghts", tmp_path / "liggghts" / f"slow-{'cd' * 10}", 100, 100.0,
                  time.perf_counter())
    p.submitted("k", run)
    partial = run.final.with_name(run.final.name + f"{PARTIAL}host-1-{time.time_ns()}")
    partial.mkdir(parents=True)
    p.status()
    assert p.remaining() == pytest.approx(100.0, abs=1.0)  # no step yet: the estimate
    time.sleep(0.5)
    (partial / "probe0.dump").write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: TIMESTEP\n25\n"
                                         "ITEM: NUMBER OF ATOMS\n2\nITEM: TIMESTEP\n26\nITEM: NUM")
    line = p.status()
    spent = run.running_for(time.perf_counter())
    assert run.step == 26 and "step 26/100" in line
    assert spent >= 0.5 and p.remaining() == pytest.approx(spent * 74 / 26, rel=0.2)  # not 100 s less 0.5 s
