"""Run one scenario on one engine, whatever happens: every outcome is a status, never a traceback.

Each run lives in the run store (:mod:`demxval.store`) in a folder named by its content key. A
folder with a ``complete.json`` marker is reused as it is; any other state (absent, failed, or
left half-written by an interrupted run) is rerun from scratch in a fresh partial folder that is
renamed into place once the run has finished and been read. Each run folder also holds
``record.json`` (what happened), ``provenance.json`` (argv, versions, machine, times, CPU time)
and ``harness.log`` (what the harness did, with times).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import resource
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .adapters import get_adapter
from .adapters.base import EngineInfo, ReadError, RunRecord, Support, UnsupportedFeatures, execute, tail
from .adapters.mpi import SINGLETON, mpi_env
from .adapters.results import Results
from .scenarios import Scenario
from .store import (
    COMPLETE, HARNESS_LOG, PROVENANCE, RECORD, RunIdentity, RunStore, StoreError, read_json, verify, write_json_atomic,
)

_DISCOVERED: dict[tuple[str, str | None], EngineInfo] = {}
#: statuses of a run that was attempted here and gave no usable result: a failure (``demxval report``
#: exits 1). "not installed" and "unsupported" are not: no engine was started, the scene or the
#: machine rules the run out beforehand, and the report lists it as not run here.
FAILED_STATUSES = frozenset({"failed", "timeout", "unreadable", "blew up"})
#: how each engine uses more than one core: MPI ranks or OpenMP threads (others: one core)
PARALLELISM = {"liggghts": "mpi", "lammps": "mpi", "yade": "openmp"}
#: the MPI launcher for runs on more than one core (override: $DEMXVAL_MPIRUN, e.g. "srun")
MPIRUN = "mpirun"


def discover(engine: str) -> EngineInfo:
    """Engine discovery, cached per process and per value of the engine's override variable."""
    try:
        adapter = get_adapter(engine)
    except ImportError as exc:
        return _DISCOVERED.setdefault((engine, None), EngineInfo(engine, missing=f"adapter unavailable: {exc}"))
    cache = (engine, os.environ.get(adapter.env_var))
    if cache not in _DISCOVERED:
        _DISCOVERED[cache] = adapter.discover()
    return _DISCOVERED[cache]


@dataclass
class Outcome:
    """One cell of a run matrix: the scene, the engine, what happened and what came out."""

    scenario: Scenario
    engine: str
    record: RunRecord
    variant: str | None = None
    results: Results | None = None
    approximations: dict[str, Support] = field(default_factory=dict)
    key: str = ""
    reused: bool = False
    #: provenance.json of the run (argv, versions, machine, times); {} for runs never started
    provenance: dict = field(default_factory=dict)
    #: harness time of this run [s] (translate, engine, read, store, total); {} when reused
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.record.status == "ok" and self.results is not None

    @property
    def failed(self) -> bool:
        """True for a run that was attempted and failed (its status is in :data:`FAILED_STATUSES`)."""
        return self.record.status in FAILED_STATUSES

    @property
    def folder(self) -> Path | None:
        """The run's folder in the store (None for a run that never started)."""
        return Path(self.record.workdir) if self.record.workdir else None


@dataclass(frozen=True)
class Prepared:
    """A cell checked in the harness: its identity (and key), or the status that stops it early."""

    scenario: Scenario
    engine: str
    variant: str | None
    identity: RunIdentity | None
    approximations: dict[str, Support]
    early: RunRecord | None = None

    @property
    def key(self) -> str:
        return self.identity.key if self.identity else ""


def prepare(scenario: Scenario, engine: str, variant: str | None = None, *, stage: str = "run",
            upstream: tuple[str, ...] = ()) -> Prepared:
    """Discover the engine, check the scene's features and the variant, and build the run identity.

    Never raises for an engine or scene problem: ``early`` then holds a "not installed" or
    "unsupported" record and no engine is ever started for it.
    """
    info = discover(engine)
    if not info.available:
        return Prepared(scenario, engine, variant, None, {}, RunRecord(engine, "not installed", message=info.missing))
    adapter = get_adapter(engine)
    try:
        approx = adapter.check(scenario)
    except UnsupportedFeatures as exc:
        return Prepared(scenario, engine, variant, None, {},
                        RunRecord(engine, "unsupported", version=info.version, message=str(exc)))
    if variant is not None and variant not in adapter.variants:
        msg = f"{engine} has no variant {variant!r}; it has: {sorted(adapter.variants) or 'none'}"
        return Prepared(scenario, engine, variant, None, approx, RunRecord(engine, "unsupported", version=info.version,
                                                                           message=msg))
    ident = RunIdentity(scenario.canonical_json(), engine, info.version, adapter.adapter_version, variant,
                        stage, tuple(upstream))
    return Prepared(scenario, engine, variant, ident, approx)


def run_key(scenario: Scenario, engine: str, version: str, adapter_version: str, variant: str | None,
            stage: str = "run", upstream: tuple[str, ...] = ()) -> str:
    """Content key of a run (see :class:`demxval.store.RunIdentity`)."""
    return RunIdentity(scenario.canonical_json(), engine, version, adapter_version, variant, stage,
                       tuple(upstream)).key


def run_scenario(scenario: Scenario, engine: str, store: Path | RunStore, *, variant: str | None = None,
                 timeout: float = 600.0, stage: str = "run", upstream: tuple[str, ...] = (),
                 cores: int = 1) -> Outcome:
    """Run (or reuse) ``scenario`` on ``engine`` under ``store``; returns an :class:`Outcome`."""
    store = store if isinstance(store, RunStore) else RunStore(store)
    prep = prepare(scenario, engine, variant, stage=stage, upstream=upstream)
    if prep.early is not None:
        return Outcome(scenario, engine, prep.early, variant)
    if store.is_complete(store.folder(prep.identity), prep.key):
        out = load_outcome(prep, store, reused=True)
        if out.ok:
            return out  # else: marked unreadable by load_outcome, and run again now
    store.ensure_writable()
    record, results, provenance, timings = execute_run(prep, store, timeout=timeout, cores=cores)
    return Outcome(scenario, engine, record, variant, results, prep.approximations, prep.key, False, provenance,
                   timings)


def load_outcome(prep: Prepared, store: RunStore, reused: bool) -> Outcome:
    """The outcome of a finished run, read back from its folder (results re-read by the adapter)."""
    folder = store.folder(prep.identity)
    data = read_json(folder / RECORD)
    fields = {f.name for f in dataclasses.fields(RunRecord)}
    record = RunRecord(**{k: v for k, v in data.items() if k in fields}) if data else \
        RunRecord(prep.engine, "unreadable", str(folder), message=f"no {RECORD} in {folder}")
    record.workdir = str(folder)  # where it is now, even if the store was moved
    out = Outcome(prep.scenario, prep.engine, record, prep.variant, None, prep.approximations, prep.key, reused,
                  read_json(folder / PROVENANCE))
    stored_ok = record.status == "ok"
    problem = verify(folder, read_json(folder / COMPLETE)) if stored_ok else None
    if problem is not None:
        record.status, record.message = "unreadable", f"stored run changed: {problem}"
    out = validate(get_adapter(prep.engine), prep.scenario, out, folder)
    if stored_ok and not out.ok:
        store.mark_unreadable(folder, record.message)  # never reused as ok: rerun next time
    return out


# ----------------------------------------------------------------------------- one engine run
class HarnessLog:
    """The per-run log: one timestamped line per thing the harness did."""

    def __init__(self, path: Path):
        self.path, self.t0 = Path(path), time.perf_counter()

    def __call__(self, msg: str) -> None:
        with open(self.path, "a") as f:
            f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} +{time.perf_counter() - self.t0:8.3f}s {msg}\n")


def execute_run(prep: Prepared, store: RunStore, *, timeout: float, cores: int = 1,
                context: dict | None = None) -> tuple[RunRecord, Results | None, dict, dict]:
    """Start the engine for ``prep`` in a fresh partial folder, read it, commit it to the store.

    Returns the record, the results (None unless ok), the provenance and the harness timings
    [s] (translate, engine, read, store). ``context`` adds to the provenance (backend, harness argv).
    """
    t_start, wall0 = time.perf_counter(), time.time()
    adapter, info = get_adapter(prep.engine), discover(prep.engine)
    missing = [k for k in prep.identity.upstream if not _upstream_complete(store, k)]
    partial = store.begin(prep.identity)
    log = HarnessLog(partial / HARNESS_LOG)
    log(f"run {prep.key}: {prep.engine} {info.version}, scenario {prep.scenario.meta.name} "
        f"({prep.scenario.content_hash()}), variant {prep.variant}, stage {prep.identity.stage}, cores {cores}")
    t0 = time.perf_counter()
    try:
        if missing:
            raise StoreError(f"upstream run(s) {', '.join(missing)} not complete in {store.root}")
        job = parallel_job(adapter.translate(prep.scenario, prep.variant), prep.engine, cores)
        if prep.identity.upstream:
            dirs = [str(store.find(k).resolve()) for k in prep.identity.upstream]
            job = dataclasses.replace(job, env={**job.env, "DEMXVAL_UPSTREAM_DIRS": json.dumps(dirs)})
    except Exception as exc:  # noqa: BLE001 - a translation bug is a status, not a crash of the matrix
        job, record = None, RunRecord(prep.engine, "failed", str(partial), version=info.version,
                                      message=f"translation failed: {type(exc).__name__}: {exc}")
    t1 = time.perf_counter()
    cpu, exclusive = _children_cpu(), _begin_exclusive()
    if job is not None:
        log(f"start {' '.join(job.argv)} (timeout {timeout:g} s)")
        record = execute(job, info, partial, timeout=timeout)
    exclusive = _end_exclusive(exclusive)
    cpu = [b - a for a, b in zip(cpu, _children_cpu(), strict=True)]
    wall1, t2 = time.time(), time.perf_counter()
    record.steps = prep.scenario.n_steps
    log(f"engine finished: {record.status} (exit code {record.returncode}) after {record.wall_time:.3f} s")
    out = validate(adapter, prep.scenario, Outcome(prep.scenario, prep.engine, record, prep.variant), partial)
    t3 = time.perf_counter()
    log(f"read: {record.status}{' (' + record.message + ')' if record.message else ''}")
    record.workdir = str(store.folder(prep.identity))
    timings = {"translate": t1 - t0, "engine": t2 - t1, "read": t3 - t2}
    provenance = _provenance(prep, info, adapter, record, wall0, wall1, cpu if exclusive else None, cores,
                             timings, context)
    write_json_atomic(partial / RECORD, record.to_json())
    write_json_atomic(partial / PROVENANCE, provenance)
    log("committed" if out.ok else "stored as failed (rerun next time)")
    store.commit(prep.identity, partial, out.ok)
    timings.update(store=time.perf_counter() - t3, total=time.perf_counter() - t_start)
    return record, out.results, provenance, timings


def _upstream_complete(store: RunStore, key: str) -> bool:
    try:
        return store.is_complete(store.find(key), key)
    except StoreError:
        return False


def run_cores(engine: str, requested: int) -> int:
    """Cores a run of ``engine`` can use when given ``requested`` (1 for engines without parallelism)."""
    return max(1, int(requested)) if engine in PARALLELISM else 1


def parallel_job(job, engine: str, cores: int):
    """The job on ``cores`` cores: ``mpirun -np N`` for MPI engines; OMP_NUM_THREADS for all.

    OMP_NUM_THREADS is always set (to 1 for a one-core run) so that no engine spreads over the
    cores the scheduler gave to other runs.
    """
    cores = run_cores(engine, cores)
    env = {**job.env, "OMP_NUM_THREADS": str(cores)}
    argv = job.argv
    if PARALLELISM.get(engine) == "mpi":
        env.update(mpi_env(cores))  # adapters/mpi.py: the one place the MPI environment is set
        if cores > 1:
            for k in SINGLETON:
                env.pop(k, None)
            argv = (*os.environ.get("DEMXVAL_MPIRUN", MPIRUN).split(), "-np", str(cores), *job.argv)
    return dataclasses.replace(job, argv=argv, env=env)


def validate(adapter, scenario: Scenario, outcome: Outcome, workdir: Path) -> Outcome:
    """Read results of a finished run; mark unreadable or blown-up output with a status."""
    rec = outcome.record
    if rec.status != "ok":
        return outcome
    try:
        results = adapter.read_results(scenario, workdir)
    except (ReadError, OSError, ValueError, KeyError) as exc:
        rec.status, rec.message = "unreadable", f"{type(exc).__name__}: {exc}"
        rec.log_tail = "\n".join(filter(None, [tail(workdir / "stdout.log"), tail(workdir / "stderr.log")]))
        return outcome
    numeric = results.particles.select_dtypes("number").to_numpy()
    if numeric.size and not np.isfinite(numeric).all():
        rec.status, rec.message = "blew up", "non-finite values in the particle output"
        rec.log_tail = tail(workdir / "stdout.log")
        return outcome
    outcome.results = results
    return outcome


_read = validate  # the earlier name


# ----------------------------------------------------------------------------- provenance
_LOCK = threading.Lock()
_ACTIVE = [0, 0]  # runs in progress in this process, runs started so far


def _begin_exclusive() -> tuple[int, bool]:
    with _LOCK:
        alone = _ACTIVE[0] == 0
        _ACTIVE[0] += 1
        _ACTIVE[1] += 1
        return _ACTIVE[1], alone


def _end_exclusive(token: tuple[int, bool]) -> bool:
    """True if no other run of this process overlapped (then the children's CPU time is ours)."""
    with _LOCK:
        _ACTIVE[0] -= 1
        return token[1] and _ACTIVE[1] == token[0]


def _children_cpu() -> tuple[float, float]:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime, ru.ru_stime


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t))


def _provenance(prep, info, adapter, record, start, end, cpu, cores, timings, context) -> dict:
    """What produced this run: argv, versions, scenario hash, machine, times, exit status."""
    from .reports.provenance import cpu_model

    return {
        "key": prep.key, "stage": prep.identity.stage, "upstream": list(prep.identity.upstream),
        "scenario": prep.scenario.meta.name, "scenario_hash": prep.scenario.content_hash(),
        "engine": prep.engine, "engine_version": info.version, "adapter_version": adapter.adapter_version,
        "variant": prep.variant, "engine_argv": record.argv, "harness_argv": (context or {}).get("argv", sys.argv),
        "backend": (context or {}).get("backend", "in-process"), "cores": run_cores(prep.engine, cores),
        "machine": {"host": socket.gethostname(), "cpu": cpu_model(), "cores": os.cpu_count(),
                    "os": platform.platform(), "python": sys.version.split()[0]},
        "demxval": _demxval_version(),
        "start": _iso(start), "end": _iso(end), "start_unix": start, "end_unix": end,
        "wall_time": end - start, "engine_wall_time": record.wall_time,
        "cpu_time": None if cpu is None else {"user": cpu[0], "system": cpu[1], "total": cpu[0] + cpu[1]},
        "cpu_time_note": "engine process (getrusage of children)" if cpu is not None else
                         "not measured: other runs shared this process",
        "exit_status": {"status": record.status, "returncode": record.returncode, "message": record.message},
        "timings": dict(timings),
    }


def _demxval_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("demxval")
    except PackageNotFoundError:
        return "unknown"


def describe(outcome: Outcome) -> str:
    """One line: engine, scene, status, wall time."""
    rec = outcome.record
    wall = f"{rec.wall_time:.2f} s" if rec.wall_time else ""
    extra = f" ({rec.message})" if rec.message and rec.status != "ok" else ""
    reused = " [reused]" if outcome.reused else ""
    name = outcome.scenario.meta.name + (f"[{outcome.variant}]" if outcome.variant else "")
    return f"{outcome.engine:9s} {name:28s} dt={outcome.scenario.dt:.3e} {rec.status}{extra} {wall}{reused}"


def finite(x: float) -> bool:
    """True for a finite float."""
    return x is not None and math.isfinite(x)
