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
import functools
import json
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
from .adapters.staged import BUDGET_ENV
from .scenarios import Scenario
from .status import Status
from .metrics.health import HEALTH_BOUNDS, check_health
from .metrics.protocol import steps_run
from .store import (
    COMPLETE, HARNESS_LOG, PROVENANCE, RECORD, RunIdentity, RunStore, StoreError, read_json, verify, write_json_atomic,
)

_DISCOVERED: dict[tuple[str, str | None], EngineInfo] = {}
#: a Python runner stops itself (status "stalled", with the step it reached) at this fraction of
#: the run's timeout, before the harness kills it
RUNNER_BUDGET = 0.8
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


def discover_all(engines) -> dict[str, EngineInfo]:
    """:func:`discover` of several engines at once (threads: each asks its engine for its version in
    a process of its own, YADE's taking 1 s), so a harness starts in the time of the slowest."""
    from concurrent.futures import ThreadPoolExecutor

    engines = list(dict.fromkeys(engines))
    with ThreadPoolExecutor(max_workers=max(1, len(engines))) as pool:
        return dict(zip(engines, pool.map(discover, engines)))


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
        return self.record.status == Status.OK and self.results is not None

    @property
    def failed(self) -> bool:
        """True for a run that was attempted and failed (:attr:`demxval.status.Status.failed`)."""
        return Status(self.record.status).failed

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


def outcome_of(prep: Prepared, record: RunRecord, *, results: Results | None = None, reused: bool = False,
               provenance: dict | None = None, timings: dict | None = None) -> Outcome:
    """The :class:`Outcome` of a prepared cell with what happened to it: the one place one is built.

    A cell stopped early (``prep.early``: not installed, unsupported) has no key and no
    approximations; any other carries its key and the approximations its check found.
    """
    started = prep.early is None
    return Outcome(scenario=prep.scenario, engine=prep.engine, record=record, variant=prep.variant, results=results,
                   approximations=dict(prep.approximations) if started else {}, key=prep.key if started else "",
                   reused=reused, provenance=dict(provenance or {}), timings=dict(timings or {}))


def prepare(scenario: Scenario, engine: str, variant: str | None = None, *, stage: str = "run",
            upstream: tuple[str, ...] = ()) -> Prepared:
    """Discover the engine, check the scene's features and the variant, and build the run identity.

    Never raises for an engine or scene problem: ``early`` then holds a "not installed" or
    "unsupported" record and no engine is ever started for it.
    """
    info = discover(engine)
    if not info.available:
        return Prepared(scenario, engine, variant, None, {}, RunRecord(engine, Status.NOT_INSTALLED, message=info.missing))
    adapter = get_adapter(engine)
    try:
        approx = adapter.check(scenario)
    except UnsupportedFeatures as exc:
        return Prepared(scenario, engine, variant, None, {},
                        RunRecord(engine, Status.UNSUPPORTED, version=info.version, message=str(exc)))
    if variant is not None and variant not in adapter.variants:
        msg = f"{engine} has no variant {variant!r}; it has: {sorted(adapter.variants) or 'none'}"
        return Prepared(scenario, engine, variant, None, approx, RunRecord(engine, Status.UNSUPPORTED, version=info.version,
                                                                           message=msg))
    ident = RunIdentity(scenario.canonical_json(), engine, info.version, adapter.adapter_version, variant,
                        stage, tuple(upstream), scene_name=scenario.meta.name)
    return Prepared(scenario, engine, variant, ident, approx)


def run_scenario(scenario: Scenario, engine: str, store: Path | RunStore, *, variant: str | None = None,
                 timeout: float = 600.0, stage: str = "run", upstream: tuple[str, ...] = (),
                 cores: int = 1) -> Outcome:
    """Run (or reuse) ``scenario`` on ``engine`` under ``store``; returns an :class:`Outcome`."""
    store = store if isinstance(store, RunStore) else RunStore(store)
    prep = prepare(scenario, engine, variant, stage=stage, upstream=upstream)
    if prep.early is not None:
        return outcome_of(prep, prep.early)
    if store.is_complete(store.folder(prep.identity), prep.key):
        out = load_outcome(prep, store, reused=True)
        if Status(out.record.status).final:  # ok, or a kept blow-up (a result too)
            return out  # else: marked unreadable by load_outcome, and run again now
    store.ensure_writable()
    record, results, provenance, timings = execute_run(prep, store, timeout=timeout, cores=cores)
    return outcome_of(prep, record, results=results, provenance=provenance, timings=timings)


def record_from_json(data: dict | None, engine: str) -> RunRecord:
    """A :class:`RunRecord` from its JSON (``record.json``, a worker's answer): unknown keys are left
    out, and a record without a status is a failure."""
    fields = {f.name for f in dataclasses.fields(RunRecord)}
    return RunRecord(**{"engine": engine, "status": Status.FAILED, **{k: v for k, v in (data or {}).items() if k in fields}})


def load_outcome(prep: Prepared, store: RunStore, reused: bool, record: RunRecord | None = None,
                 timings: dict | None = None, results: Results | None = None) -> Outcome:
    """The outcome of a finished run, read back from the store: the one read-back path.

    Parameters
    ----------
    prep : Prepared
        The cell.
    store : RunStore
    reused : bool
        The run was in the store before (not run now).
    record : RunRecord, optional
        What the backend that just ran it answered; without it the stored ``record.json`` is read
        and the run's files are checked against their checksums (a stored run may have changed).
    timings : dict, optional
        The harness timings of a run just done (a "reread" time is added to them).
    results : Results, optional
        The results as the run's own process parsed them (serial backend: the same process);
        otherwise they are taken from the store's derived values, else parsed from the folder
        (:func:`read_stored`).

    A run stored as ok that does not read back is marked unreadable in the store (never reused
    as ok: it is run again next time).
    """
    t0 = time.perf_counter()
    if record is None:
        folder = store.folder(prep.identity)
        data = read_json(folder / RECORD)
        record = record_from_json(data, prep.engine) if data else \
            RunRecord(prep.engine, Status.UNREADABLE, str(folder), message=f"no {RECORD} in {folder}")
        record.workdir = str(folder)  # where it is now, even if the store was moved
        problem = verify(folder, read_json(folder / COMPLETE)) if record.status == Status.OK else None
        if problem is not None:
            record.status, record.message = Status.UNREADABLE, f"stored run changed: {problem}"
    elif not record.workdir:  # never started (an upstream run failed, a harness error in the worker)
        return outcome_of(prep, record, reused=reused, timings=timings)
    folder = Path(record.workdir)
    stored_ok = record.status == Status.OK
    out = outcome_of(prep, record, reused=reused, provenance=read_json(folder / PROVENANCE), timings=timings)
    if results is not None and stored_ok:
        out.results = results
    else:
        out = read_stored(out, store, folder)
    if timings is not None:
        out.timings["reread"] = time.perf_counter() - t0
    if stored_ok and not out.ok:
        store.mark_unreadable(folder, record.message)  # never reused as ok: rerun next time
    return out


def read_stored(outcome: Outcome, store: RunStore, folder: Path) -> Outcome:
    """:func:`validate` for a committed run: its results as parsed when it was committed (kept in
    the store's derived values, :mod:`demxval.derived`), else parsed again from its folder (and kept).
    A run whose files no longer match their checksums (status already "unreadable") is not read."""
    from .derived import keep_results, stored_results

    if outcome.record.status != Status.OK or not outcome.key:
        return validate(get_adapter(outcome.engine), outcome.scenario, outcome, folder)
    results = stored_results(store.root, outcome.key)
    if results is not None:
        outcome.results = results
        return outcome
    outcome = validate(get_adapter(outcome.engine), outcome.scenario, outcome, folder)
    if outcome.ok:
        keep_results(store.root, outcome.key, outcome.results)
    return outcome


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
        # checked in prepare (the harness's, or a Dask worker's own): trusted, as the key is
        job = parallel_job(adapter.translate(prep.scenario, prep.variant, checked=True), prep.engine, cores)
        job = dataclasses.replace(job, env={**job.env, BUDGET_ENV: f"{RUNNER_BUDGET * timeout:g}"})
        if prep.identity.upstream:
            dirs = [str(store.find(k).resolve()) for k in prep.identity.upstream]
            job = dataclasses.replace(job, env={**job.env, "DEMXVAL_UPSTREAM_DIRS": json.dumps(dirs)})
    except Exception as exc:  # noqa: BLE001 - a translation bug is a status, not a crash of the matrix
        job, record = None, RunRecord(prep.engine, Status.FAILED, str(partial), version=info.version,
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
    out = validate(adapter, prep.scenario, outcome_of(prep, record), partial)
    t3 = time.perf_counter()
    log(f"read: {record.status}{' (' + record.message + ')' if record.message else ''}")
    record.workdir = str(store.folder(prep.identity))
    timings = {"translate": t1 - t0, "engine": t2 - t1, "read": t3 - t2}
    provenance = _provenance(prep, info, adapter, record, wall0, wall1, cpu if exclusive else None, cores,
                             timings, context)
    provenance.update(_size(prep.scenario, out.results))
    write_json_atomic(partial / RECORD, record.to_json())
    write_json_atomic(partial / PROVENANCE, provenance)
    final = Status(record.status).final
    if out.ok:  # parsed once: whoever reads this run back takes these tables (demxval.derived)
        from .derived import keep_results

        keep_results(store.root, prep.key, out.results)
    log("committed" if out.ok else ("committed as blown up" if final else "stored as failed (rerun next time)"))
    store.commit(prep.identity, partial, final)
    timings.update(store=time.perf_counter() - t3, total=time.perf_counter() - t_start)
    return record, out.results, provenance, timings


def may_end_early(scenario: Scenario) -> bool:
    """True for a scene with stages that end when a criterion holds (``until``): its steps are a bound."""
    return any(st.until is not None for st in scenario.stages)


def _size(scenario: Scenario, results: Results | None) -> dict:
    """What the cost model calibrates on (:mod:`demxval.cost`): particles, planned and run steps."""
    out = {"particles": len(scenario.particles), "planned_steps": scenario.n_steps,
           "ends_early": may_end_early(scenario)}
    return {**out, "steps_run": steps_run(scenario, results)} if results is not None else out


def _upstream_complete(store: RunStore, key: str) -> bool:
    try:
        return store.is_complete(store.find(key), key)
    except StoreError:
        return False


def parallelism(engine: str) -> str | None:
    """How ``engine`` uses more than one core (its adapter's :attr:`~demxval.adapters.base.Adapter.parallelism`:
    "mpi", "openmp" or None for one core; None for an engine whose adapter is unknown or unimportable)."""
    try:
        return get_adapter(engine).parallelism
    except (ValueError, ImportError):
        return None


def run_cores(engine: str, requested: int) -> int:
    """Cores a run of ``engine`` can use when given ``requested`` (1 for engines without parallelism)."""
    return max(1, int(requested)) if parallelism(engine) else 1


def parallel_job(job, engine: str, cores: int):
    """The job on ``cores`` cores: ``mpirun -np N`` for MPI engines; OMP_NUM_THREADS for all.

    OMP_NUM_THREADS is always set (to 1 for a one-core run) so that no engine spreads over the
    cores the scheduler gave to other runs.
    """
    cores = run_cores(engine, cores)
    env = {**job.env, "OMP_NUM_THREADS": str(cores)}
    argv = job.argv
    if parallelism(engine) == "mpi":
        env.update(mpi_env(cores))  # adapters/mpi.py: the one place the MPI environment is set
        if cores > 1:
            for k in SINGLETON:
                env.pop(k, None)
            argv = (*os.environ.get("DEMXVAL_MPIRUN", MPIRUN).split(), "-np", str(cores), *job.argv)
    return dataclasses.replace(job, argv=argv, env=env)


def validate(adapter, scenario: Scenario, outcome: Outcome, workdir: Path) -> Outcome:
    """Read a finished run's results and judge its health (:mod:`demxval.metrics.health`).

    A run the engine stopped itself because it blew up (lost atoms, a runner's watchdog), or whose
    results fail a health check, gets the status "blew up" with the reason and the first failing
    step (its results are dropped: nothing downstream may use them); warnings go to
    ``record.flags``; the engine's loop time to ``record.loop_time`` and ``results.meta``.
    """
    rec = outcome.record
    events = _events(adapter, scenario, workdir)
    if rec.status in (Status.FAILED, Status.TIMEOUT):
        blow = next((e for e in events if e.blow_up), None)
        if blow is not None:
            rec.status, rec.message = Status.BLEW_UP, blow.message
        elif any(e.kind == "stalled" for e in events):  # the runner's own wall-clock budget
            rec.status, rec.message = Status.TIMEOUT, next(e.message for e in events if e.kind == "stalled")
    if rec.status != Status.OK:
        return outcome
    try:
        results = adapter.read_results(scenario, workdir)
    except (ReadError, OSError, ValueError, KeyError) as exc:
        rec.status, rec.message = Status.UNREADABLE, f"{type(exc).__name__}: {exc}"
        rec.log_tail = "\n".join(filter(None, [tail(workdir / "stdout.log"), tail(workdir / "stderr.log")]))
        return outcome
    layers = [ls.position for ls in results.layers if ls.position.size and not np.isfinite(ls.position).all()]
    if layers:
        rec.status, rec.message = Status.BLEW_UP, "non-finite values in the layers output"
        rec.log_tail = tail(workdir / "stdout.log")
        return outcome
    _timing(rec, results)
    health = check_health(scenario, results, events, HEALTH_BOUNDS)
    results.meta["health"] = health.to_json()
    rec.flags = health.flags
    if health.blew_up:
        rec.status, rec.message = Status.BLEW_UP, health.first_blow_up.message
        rec.log_tail = tail(workdir / "stdout.log")
        return outcome
    outcome.results = results
    return outcome


def _events(adapter, scenario: Scenario, workdir: Path | None) -> list:
    """The engine's own reports on its run; an adapter bug here must not lose the run."""
    if workdir is None or not Path(workdir).is_dir():
        return []
    try:
        return list(adapter.log_events(scenario, Path(workdir)))
    except Exception:  # noqa: BLE001 - a garbled log is no verdict
        return []


def _timing(rec: RunRecord, results: Results) -> None:
    """Loop time (the engine's own) into the record, start-up (the rest of the wall time) into the meta."""
    loop = results.meta.get("loop_time")
    rec.loop_time = float(loop) if loop is not None else None
    if rec.loop_time is not None and rec.wall_time:
        results.meta["startup_time"] = max(0.0, rec.wall_time - rec.loop_time)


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
    return {
        "key": prep.key, "stage": prep.identity.stage, "upstream": list(prep.identity.upstream),
        "scenario": prep.scenario.meta.name, "scenario_hash": prep.scenario.content_hash(),
        "engine": prep.engine, "engine_version": info.version, "adapter_version": adapter.adapter_version,
        "variant": prep.variant, "engine_argv": record.argv, "harness_argv": (context or {}).get("argv", sys.argv),
        "backend": (context or {}).get("backend", "in-process"), "cores": run_cores(prep.engine, cores),
        "machine": dict(_machine()),
        "demxval": _demxval_version(),
        "start": _iso(start), "end": _iso(end), "start_unix": start, "end_unix": end,
        "wall_time": end - start, "engine_wall_time": record.wall_time,
        "cpu_time": None if cpu is None else {"user": cpu[0], "system": cpu[1], "total": cpu[0] + cpu[1]},
        "cpu_time_note": "engine process (getrusage of children)" if cpu is not None else
                         "not measured: other runs shared this process",
        "exit_status": {"status": record.status, "returncode": record.returncode, "message": record.message},
        "timings": dict(timings),
    }


@functools.lru_cache(maxsize=1)
def _machine() -> dict:
    """Host, CPU, cores, OS, Python: once per process (platform.platform() reads the interpreter's binary)."""
    from .machine import cpu_model

    return {"host": socket.gethostname(), "cpu": cpu_model(), "cores": os.cpu_count(), "os": platform.platform(),
            "python": sys.version.split()[0]}


@functools.lru_cache(maxsize=1)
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
    extra = f" ({rec.message})" if rec.message and rec.status != Status.OK else ""
    reused = " [reused]" if outcome.reused else ""
    name = outcome.scenario.meta.name + (f"[{outcome.variant}]" if outcome.variant else "")
    return f"{outcome.engine:9s} {name:28s} dt={outcome.scenario.dt:.3e} {rec.status}{extra} {wall}{reused}"
