"""Running a matrix of cells (scenario x engine x variant) through the run store and a backend.

The execution layer: it knows runs, not studies. A study (``demxval.studies``) builds its cells
and hands the outcomes to its report writer; this module reuses complete runs of the store,
estimates and guards the cost, dispatches the rest (respecting upstream runs and core counts)
and reads every outcome back.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .adapters.base import RunRecord
from .backends import Backend, Task, check_backend_args, machine_cores, make_backend
from .cost import DEFAULT_MAX_COST, CostModel, RunSpec, check_budget, estimate, format_estimate
from .progress import MatrixProgress, Running
from .runner import (Outcome, Prepared, describe, discover, load_outcome, may_end_early, outcome_of,
                     prepare, record_from_json, run_cores)
from .scenarios import Scenario
from .status import Status
from .store import RunStore


@dataclass(frozen=True)
class Cell:
    """One run of a matrix."""

    scenario: Scenario
    engine: str
    variant: str | None = None
    #: protocol stage, and the keys of the runs it starts from (a sweep names its packing's key)
    stage: str = "run"
    upstream: tuple[str, ...] = ()



def run_matrix(cells: list[Cell], store: Path, timeout: float, workers: int | None = None, *,
               backend: str | Backend = "pool", scheduler: str | None = None, cores_per_run: int = 1,
               max_cost: float | None = DEFAULT_MAX_COST, yes: bool = False, ask=None,
               quiet: bool = False, verbose: bool = False, stream=None, cost_model: CostModel | None = None
               ) -> list[Outcome]:
    """Run every cell through a backend, reusing complete runs of the store; one outcome per cell.

    Parameters
    ----------
    cells : list of Cell
    store : path
        The run store (:class:`demxval.store.RunStore`); runs complete there are not rerun.
    timeout : float
        Per-run timeout [s].
    workers : int, optional
        Runs at once (default: the machine's cores divided by ``cores_per_run``).
    backend : {"serial", "pool", "dask"} or Backend
        Where engines run; an already built :class:`demxval.backends.Backend` is used as is (and
        not closed). ``scheduler`` (a Dask address) implies "dask".
    cores_per_run : int
        Cores per run (MPI ranks, OpenMP threads), accounted so the machine is not oversubscribed.
    max_cost, yes, ask
        Refuse a matrix whose estimated wall time exceeds ``max_cost`` s, unless ``yes`` or
        ``ask(question)`` returns True (see :func:`demxval.cost.check_budget`).
    quiet, verbose, stream
        Output: failures only / also reused runs and folders; where to (default stderr).
    cost_model : CostModel, optional
        What estimates the runs to do (default: calibrated on the store's runs,
        :meth:`demxval.cost.CostModel.from_store`).

    Raises
    ------
    StoreError, BackendError, CostRefused
        Before any engine starts: a store that is not writable, bad core counts or a scheduler
        that does not answer, a cost above the limit.
    """
    stream = stream or sys.stderr
    rs = RunStore(Path(store).resolve())
    rs.ensure_writable()
    if not isinstance(backend, Backend):
        check_backend_args(backend, scheduler, workers, cores_per_run)
    preps = [prepare(c.scenario, c.engine, c.variant, stage=c.stage, upstream=c.upstream) for c in cells]
    reused, unreadable = _read_back(preps, rs)
    todo = {p.key: p for p in preps if p.early is None and p.key not in reused}
    model = cost_model or (CostModel.from_store(rs.root) if todo else CostModel())
    est = estimate([_spec(p, cores_per_run) for p in todo.values()], slots=_slots(backend, workers, cores_per_run),
                   model=model)
    if todo and not quiet:
        print(format_estimate(est), file=stream, flush=True)
    check_budget(est, max_cost, yes=yes, ask=ask)
    mode = "quiet" if quiet else None
    progress = MatrixProgress(len({p.key or id(p) for p in preps}), stream=stream, mode=mode, verbose=verbose,
                              slots=est.slots)
    for p in preps:
        if p.early is not None:
            progress.finished(str(id(p)), describe(outcome_of(p, p.early)), ok=False,
                              reused=False, skipped=True)
    for key, out in reused.items():
        status = "" if out.ok else f" {out.record.status} ({out.record.message})"
        progress.finished(key, f"{_label(out)} reused {key[:8]}{status}", ok=out.ok, reused=True)
    for p, out in unreadable:
        progress.note(f"{_label(p)} stored run did not read back ({out.record.status}: {out.record.message}); "
                      "marked and run again", always=True)
    done = _dispatch(list(todo.values()), rs, timeout, backend, scheduler, workers, cores_per_run, progress, model)
    outcomes = [_outcome(p, rs, {**reused, **done}) for p in preps]
    progress.close()
    return outcomes


def _read_back(preps: list[Prepared], rs: RunStore) -> tuple[dict[str, Outcome], list[tuple[Prepared, Outcome]]]:
    """Read back every run the store holds complete: key -> outcome of those that read back as a
    final result (ok, or a kept blow-up: reused), and the (cell, outcome) of those that did not,
    which :func:`demxval.runner.load_outcome` has marked unreadable in the store, so they are run
    again like any run not in the store."""
    reused: dict[str, Outcome] = {}
    failed: dict[str, tuple[Prepared, Outcome]] = {}
    for p in preps:
        if p.early is not None or p.key in reused or p.key in failed or not rs.is_complete(rs.folder(p.identity), p.key):
            continue
        out = load_outcome(p, rs, reused=True)
        if Status(out.record.status).final:
            reused[p.key] = out
        else:
            failed[p.key] = (p, out)
    return reused, list(failed.values())


def _slots(backend, workers, cores_per_run) -> int:
    if isinstance(backend, Backend):
        return backend.slots
    return 1 if backend == "serial" else (workers or max(1, machine_cores() // max(1, cores_per_run)))


def _dispatch(todo: list[Prepared], rs: RunStore, timeout, backend, scheduler, workers, cores_per_run,
              progress: MatrixProgress, model: CostModel) -> dict[str, Outcome]:
    """Run the cells to do on the backend (built here unless given); key -> outcome, read back."""
    if not todo:
        return {}
    owned = not isinstance(backend, Backend)
    if owned and backend != "serial" and scheduler is None:  # no more local workers than runs to do
        workers = min(workers or max(1, machine_cores() // cores_per_run), len(todo))
    be = make_backend(backend, scheduler=scheduler, workers=workers, cores_per_run=cores_per_run,
                      warn=lambda msg: progress.note(msg, always=True), log_dir=rs.root / ".logs") if owned else backend
    be.prepare(len(todo))
    progress.note(f"running {len(todo)} run(s) on {be.describe()}")
    dispatch = _Dispatch(todo, be, rs, timeout, cores_per_run, progress, model)
    try:
        dispatch.run()
    except BaseException:
        be.abort(rs.root)  # Ctrl-C or a bug: stop the engines this harness started in the store
        raise
    finally:
        if owned:
            be.close()
    return dispatch.outcomes


class _Dispatch:
    """Submits a run when its cores are free (never more than the backend's capacity) and the runs
    it starts from (upstream keys in this matrix) have finished; reads each run back from the store
    as it finishes, and counts it by what the read-back found."""

    def __init__(self, todo, be: Backend, rs: RunStore, timeout: float, cores_per_run: int, progress: MatrixProgress,
                 model: CostModel):
        self.be, self.rs, self.timeout, self.model = be, rs, timeout, model
        # longest first (by the estimate; upstream runs still go before what starts from them): the
        # last runs to finish are short ones, so no slot idles behind one long run at the end
        self.waiting = sorted(todo, key=lambda p: -model.seconds(_spec(p, cores_per_run)))
        self.cores_per_run, self.progress = cores_per_run, progress
        self.keys = {p.key for p in todo}
        self.inflight: dict = {}
        self.used = 0
        self.outcomes: dict[str, Outcome] = {}
        self.context = {"argv": list(sys.argv)}
        for p in self.waiting:
            progress.queued(p.key, self.model.seconds(_spec(p, cores_per_run)))

    def run(self) -> None:
        while self.waiting or self.inflight:
            self.submit_ready()
            for handle in self.be.wait(list(self.inflight), timeout=0.5) if self.inflight else []:
                p = self.inflight.pop(handle)
                self.used -= _cores(p, self.cores_per_run)
                self.finish(p, self.be.result(handle))
            self.progress.tick()

    def upstream_state(self, p: Prepared) -> str:
        """"ready", "wait" (an upstream run of this matrix is not finished) or "failed"."""
        for k in p.identity.upstream:
            if k in self.outcomes:
                if not self.outcomes[k].ok:
                    return "failed"
            elif k in self.keys:
                return "wait"
        return "ready"  # upstream runs not in this matrix are checked by the worker

    def submit_ready(self) -> None:
        for p in list(self.waiting):
            state = self.upstream_state(p)
            if state == "wait":
                continue
            if state == "failed":
                self.waiting.remove(p)
                msg = f"not run: an upstream run ({', '.join(p.identity.upstream)}) failed"
                self.finish(p, {"key": p.key, "launched": False, "reused": False, "timings": {},
                                "record": {"engine": p.engine, "status": Status.FAILED, "message": msg}})
                continue
            cores = _cores(p, self.cores_per_run)
            if self.be.capacity is not None and self.used + cores > self.be.capacity and self.inflight:
                return  # keep the order: the first run waiting gets the next free cores
            self.waiting.remove(p)
            self.inflight[self.be.submit(_task(p, self.rs, self.timeout, self.cores_per_run, self.context))] = p
            self.used += cores
            self.progress.submitted(p.key, Running(_label(p), p.engine, self.rs.folder(p.identity), p.scenario.n_steps,
                                                   self.model.seconds(_spec(p, self.cores_per_run)),
                                                   time.perf_counter()))

    def finish(self, p: Prepared, res: dict) -> None:
        out = self.outcomes[p.key] = _read_run(p, self.rs, res)
        rec = out.record
        line = f"{_label(p)} {rec.status}" + (f" ({rec.message})" if rec.message and rec.status != Status.OK else "")
        line += f" {rec.wall_time:.2f} s" + (f" -> {rec.workdir}" if self.progress.verbose else "")
        self.progress.finished(p.key, line, ok=out.ok, reused=out.reused, wall=rec.wall_time)


def _spec(p: Prepared, cores_per_run: int) -> RunSpec:
    """What the cost model knows of a run before it starts (:class:`demxval.cost.RunSpec`)."""
    return RunSpec(p.engine, len(p.scenario.particles), p.scenario.n_steps, run_cores(p.engine, cores_per_run),
                   p.identity.stage if p.identity else "run", may_end_early(p.scenario))


def cell_key(cell: Cell) -> str:
    """The content key a cell's run will have ('' if it cannot run here): what a downstream
    stage names in ``upstream`` before anything has run."""
    return prepare(cell.scenario, cell.engine, cell.variant, stage=cell.stage, upstream=cell.upstream).key


def _cores(p: Prepared, cores_per_run: int) -> int:
    return run_cores(p.engine, cores_per_run)


def _label(p: Prepared | Outcome) -> str:
    name = p.scenario.meta.name + (f"[{p.variant}]" if p.variant else "")
    return f"{p.engine:9s} {name:28s} dt={p.scenario.dt:.3e}"


def _task(p: Prepared, rs: RunStore, timeout: float, cores_per_run: int, context: dict) -> Task:
    info = discover(p.engine)
    return Task(p.identity.scenario_json, p.engine, p.variant, str(rs.root), timeout, p.identity.stage,
                p.identity.upstream, run_cores(p.engine, cores_per_run), p.key, context,
                (list(info.argv), info.version), prepared=p)


def _outcome(p: Prepared, rs: RunStore, read: dict[str, Outcome]) -> Outcome:
    """The outcome of one cell: its early status, or its run as read back (``read``: key -> outcome)."""
    if p.early is not None:
        return outcome_of(p, p.early)
    return read.get(p.key) or load_outcome(p, rs, reused=True)


def _read_run(p: Prepared, rs: RunStore, res: dict) -> Outcome:
    """The outcome of a run the backend finished (:func:`demxval.runner.load_outcome` with its answer):
    its record as the backend answered it (the object itself from an in-process run, JSON from a
    worker process), its results as parsed in the run's process when that is this one."""
    record = res.get("record")
    if not isinstance(record, RunRecord):
        record = record_from_json(record, p.engine)
    return load_outcome(p, rs, bool(res.get("reused")), record=record, timings=res.get("timings") or {},
                        results=res.get("results"))

