"""Named suites: a run matrix (scenarios x engines x variants), executed, then reported.

``quick`` is the default, the first look (a few minutes on 2 cores): ``pairs`` (the library's
pair impacts at five timesteps on every engine, the damped pair with each engine's *native*
restitution input, the oblique sweep) then ``packings-smoke`` (one small oedometric packing per
engine and the moduli of one shared packing); each part writes its own report in a sub-folder and
``report.html`` is the index. Bigger studies are named suites (``packings``: ci size, every stress
and seed).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .adapters import ENGINES, get_adapter
from .adapters.base import RunRecord
from .backends import Backend, Task, check_backend_args, machine_cores, make_backend
from .cost import DEFAULT_MAX_COST, check_budget, estimate, format_estimate, run_seconds
from .progress import MatrixProgress, Running
from .runner import Outcome, Prepared, describe, discover, load_outcome, prepare, run_cores, validate
from .scenarios import Scenario, load_scenario
from .store import PROVENANCE, RunStore, read_json

#: timesteps of the convergence study, as fractions of the Hertz contact time
DT_FRACTIONS = (1 / 25, 1 / 50, 1 / 100, 1 / 200, 1 / 400)
PAIR_SCENES = ("pair-elastic", "plane-elastic", "pair-bidisperse", "pair-damped", "pair-damped-clamped")
#: incidence angles [deg] of the oblique sweep on plane-oblique (gross sliding above ~56 deg)
OBLIQUE_ANGLES = (5.0, 15.0, 30.0, 45.0, 52.0, 60.0, 65.0, 70.0, 80.0)
OBLIQUE_SCENES = ("pair-spin",)
#: adapter variants shown beside the harness's mapping ("what the mapping is worth"), and the
#: scene each is run on (at T_c/50)
VARIANT_SCENES = {"native_damping": "pair-damped", "default_plane_geometry": "plane-elastic"}
OBLIQUE_DT_FRACTION = 1 / 100


@dataclass(frozen=True)
class Cell:
    """One run of a matrix."""

    scenario: Scenario
    engine: str
    variant: str | None = None
    #: protocol stage, and the keys of the runs it starts from (a sweep names its packing's key)
    stage: str = "run"
    upstream: tuple[str, ...] = ()


def at_fraction(sc: Scenario, fraction: float) -> Scenario:
    """The scene with its timestep set to ``fraction`` of its Hertz contact time."""
    ts = sc.timestep.model_dump(mode="json")
    ts.update(value=None, fraction=fraction, of="hertz")
    return sc.with_changes(timestep=ts)


def at_angle(sc: Scenario, degrees: float) -> Scenario:
    """A one-bead-on-a-plane scene re-aimed at ``degrees`` from the wall normal, same speed.

    The tangential velocity keeps the base scene's direction; the run lasts the approach, 1.5 elastic contact
    times at the new normal speed and a margin of a quarter of that.
    """
    import math

    from .scenarios.physics import effective_youngs_modulus, hertz_contact_time

    p, w = sc.particles[0], sc.walls[0]
    speed = math.sqrt(sum(v * v for v in p.velocity))
    th = math.radians(degrees)
    v_t, v_n = speed * math.sin(th), speed * math.cos(th)
    tang = [0.0 if k == w.axis else p.velocity[k] for k in range(3)]
    norm_t = math.sqrt(sum(c * c for c in tang))
    if norm_t == 0.0:
        tang, norm_t = [1.0 if k == (w.axis + 2) % 3 else 0.0 for k in range(3)], 1.0
    vel = [v_t * c / norm_t for c in tang]
    vel[w.axis] = -w.sign * v_n
    gap = w.sign * (p.position[w.axis] - w.offset) - p.radius
    m, mw = sc.material(p.material), sc.material(w.material)
    y = effective_youngs_modulus(m.youngs_modulus, m.poisson_ratio, mw.youngs_modulus, mw.poisson_ratio)
    t_c = hertz_contact_time(y, p.radius, sc.particle_mass(0), v_n)
    meta = sc.meta.model_dump(mode="json")
    meta["name"] = f"{sc.meta.name}-{degrees:g}deg"
    particles = [p.model_dump(mode="json") | {"velocity": vel}]
    return sc.with_changes(meta=meta, particles=particles, run={"duration": (gap / v_n + 1.5 * t_c) * 1.25})


def oblique_cells(engines: list[str]) -> list[Cell]:
    """The oblique sweep of plane-oblique and the spinning pair, at OBLIQUE_DT_FRACTION."""
    base = load_scenario("plane-oblique")
    scenes = [at_fraction(at_angle(base, a), OBLIQUE_DT_FRACTION) for a in OBLIQUE_ANGLES]
    scenes += [at_fraction(load_scenario(n), OBLIQUE_DT_FRACTION) for n in OBLIQUE_SCENES]
    return [Cell(sc, e) for sc in scenes for e in engines]


def pair_matrix(engines: list[str]) -> list[Cell]:
    """The pairs suite: every pair scene at every DT_FRACTIONS, native-damping variants, oblique."""
    cells = []
    for name in PAIR_SCENES:
        base = load_scenario(name)
        for f in DT_FRACTIONS:
            cells += [Cell(at_fraction(base, f), e) for e in engines]
        for variant, scene in VARIANT_SCENES.items():
            if scene == name:
                cells += [Cell(at_fraction(base, 1 / 50), e, variant) for e in engines if variant in _variants(e)]
    return cells + oblique_cells(engines)


def _variants(engine: str) -> dict:
    try:
        return get_adapter(engine).variants
    except ImportError:
        return {}


def run_matrix(cells: list[Cell], store: Path, timeout: float, workers: int | None = None, *,
               backend: str | Backend = "pool", scheduler: str | None = None, cores_per_run: int = 1,
               max_cost: float | None = DEFAULT_MAX_COST, yes: bool = False, ask=None,
               quiet: bool = False, verbose: bool = False, stream=None) -> list[Outcome]:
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
    todo = {p.key: p for p in preps if p.early is None and not rs.is_complete(rs.folder(p.identity), p.key)}
    reused = list(dict.fromkeys(p.key for p in preps if p.early is None and p.key not in todo))
    est = estimate([(p.engine, len(p.scenario.particles), p.scenario.n_steps, run_cores(p.engine, cores_per_run))
                    for p in todo.values()], slots=_slots(backend, workers, cores_per_run))
    if todo and not quiet:
        print(format_estimate(est), file=stream, flush=True)
    check_budget(est, max_cost, yes=yes, ask=ask)
    mode = "quiet" if quiet else None
    progress = MatrixProgress(len({p.key or id(p) for p in preps}), stream=stream, mode=mode, verbose=verbose,
                              slots=est.slots)
    for p in preps:
        if p.early is not None:
            progress.finished(str(id(p)), describe(Outcome(p.scenario, p.engine, p.early, p.variant)), ok=False,
                              reused=False, skipped=True)
    for key in reused:
        progress.finished(key, f"{key[:8]} reused", ok=True, reused=True)
    done = _dispatch(list(todo.values()), rs, timeout, backend, scheduler, workers, cores_per_run, progress, stream)
    outcomes = [_outcome(p, rs, done.get(p.key)) for p in preps]
    progress.close()
    return outcomes


def _slots(backend, workers, cores_per_run) -> int:
    if isinstance(backend, Backend):
        return backend.slots
    return 1 if backend == "serial" else (workers or max(1, machine_cores() // max(1, cores_per_run)))


def _dispatch(todo: list[Prepared], rs: RunStore, timeout, backend, scheduler, workers, cores_per_run,
              progress: MatrixProgress, stream) -> dict[str, dict]:
    """Run the cells to do on the backend (built here unless given); key -> task result."""
    if not todo:
        return {}
    owned = not isinstance(backend, Backend)
    if owned and backend != "serial" and scheduler is None:  # no more local workers than runs to do
        workers = min(workers or max(1, machine_cores() // cores_per_run), len(todo))
    be = make_backend(backend, scheduler=scheduler, workers=workers, cores_per_run=cores_per_run,
                      warn=lambda msg: progress.note(msg, always=True), log_dir=rs.root / ".logs") if owned else backend
    progress.note(f"running {len(todo)} run(s) on {be.describe()}")
    dispatch = _Dispatch(todo, be, rs, timeout, cores_per_run, progress)
    try:
        dispatch.run()
    except BaseException:
        be.abort(rs.root)  # Ctrl-C or a bug: stop the engines this harness started in the store
        raise
    finally:
        if owned:
            be.close()
    return dispatch.results


class _Dispatch:
    """Submits a run when its cores are free (never more than the backend's capacity) and the runs
    it starts from (upstream keys in this matrix) have finished; collects the results."""

    def __init__(self, todo, be: Backend, rs: RunStore, timeout: float, cores_per_run: int, progress: MatrixProgress):
        self.waiting, self.be, self.rs, self.timeout = list(todo), be, rs, timeout
        self.cores_per_run, self.progress = cores_per_run, progress
        self.keys = {p.key for p in todo}
        self.inflight: dict = {}
        self.used = 0
        self.results: dict[str, dict] = {}
        self.context = {"argv": list(sys.argv)}
        for p in self.waiting:
            progress.queued(p.key, _estimate(p))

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
            if k in self.results:
                if self.results[k].get("record", {}).get("status") != "ok":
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
                                "record": {"engine": p.engine, "status": "failed", "message": msg}})
                continue
            cores = _cores(p, self.cores_per_run)
            if self.be.capacity is not None and self.used + cores > self.be.capacity and self.inflight:
                return  # keep the order: the first run waiting gets the next free cores
            self.waiting.remove(p)
            self.inflight[self.be.submit(_task(p, self.rs, self.timeout, self.cores_per_run, self.context))] = p
            self.used += cores
            self.progress.submitted(p.key, Running(_label(p), p.engine, self.rs.folder(p.identity), p.scenario.n_steps,
                                                   _estimate(p), time.perf_counter()))

    def finish(self, p: Prepared, res: dict) -> None:
        self.results[p.key] = res
        rec = res.get("record", {})
        line = f"{_label(p)} {rec.get('status', '?')}"
        line += f" ({rec.get('message')})" if rec.get("message") and rec.get("status") != "ok" else ""
        line += f" {rec.get('wall_time', 0.0):.2f} s" + (f" -> {rec.get('workdir')}" if self.progress.verbose else "")
        self.progress.finished(p.key, line, ok=rec.get("status") == "ok", reused=bool(res.get("reused")),
                               wall=rec.get("wall_time", 0.0))


def _estimate(p: Prepared) -> float:
    """Estimated engine seconds of a run (:func:`demxval.cost.run_seconds`)."""
    return run_seconds(p.engine, len(p.scenario.particles), p.scenario.n_steps)


def cell_key(cell: Cell) -> str:
    """The content key a cell's run will have ('' if it cannot run here): what a downstream
    stage names in ``upstream`` before anything has run."""
    return prepare(cell.scenario, cell.engine, cell.variant, stage=cell.stage, upstream=cell.upstream).key


def _cores(p: Prepared, cores_per_run: int) -> int:
    return run_cores(p.engine, cores_per_run)


def _label(p: Prepared) -> str:
    name = p.scenario.meta.name + (f"[{p.variant}]" if p.variant else "")
    return f"{p.engine:9s} {name:28s} dt={p.scenario.dt:.3e}"


def _task(p: Prepared, rs: RunStore, timeout: float, cores_per_run: int, context: dict) -> Task:
    info = discover(p.engine)
    return Task(p.identity.scenario_json, p.engine, p.variant, str(rs.root), timeout, p.identity.stage,
                p.identity.upstream, run_cores(p.engine, cores_per_run), p.key, context,
                (list(info.argv), info.version))


def _outcome(p: Prepared, rs: RunStore, res: dict | None) -> Outcome:
    """The outcome of one cell: its early status, or its record (and results re-read from the store)."""
    if p.early is not None:
        return Outcome(p.scenario, p.engine, p.early, p.variant)
    if res is None:  # complete before this matrix (or a duplicate cell): read back from the store
        return load_outcome(p, rs, reused=True)
    fields = {f.name for f in dataclasses.fields(RunRecord)}
    data = res.get("record") or {}
    record = RunRecord(**{"engine": p.engine, "status": "failed", **{k: v for k, v in data.items() if k in fields}})
    folder = Path(record.workdir) if record.workdir else None
    prov = read_json(folder / PROVENANCE) if folder else {}
    out = Outcome(p.scenario, p.engine, record, p.variant, None, p.approximations, p.key, bool(res.get("reused")), prov,
                  dict(res.get("timings") or {}))
    if folder is None:
        return out
    t0 = time.perf_counter()
    out = validate(get_adapter(p.engine), p.scenario, out, folder)
    out.timings["reread"] = time.perf_counter() - t0
    return out


def run_suite(name: str, out: Path, store: Path, engines: list[str] | None = None, timeout: float = 600.0,
              **options) -> Path:
    """Run a named suite and write its report into ``out``; returns the HTML path.

    ``options`` go to :func:`run_matrix` (backend, scheduler, workers, cores_per_run, max_cost,
    yes, ask, quiet, verbose).
    """
    engines = engines or list(ENGINES)
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        raise SystemExit(f"unknown engine(s) {unknown}; known: {', '.join(ENGINES)}")
    for e in engines:
        info = discover(e)
        print(f"{e:9s} {info.version if info.available else info.missing}", file=sys.stderr)
    suite, writer = SUITES[name]
    outcomes = suite(engines, lambda cells: run_matrix(cells, store, timeout, **options), Path(store))
    return writer(outcomes, engines, out)


def _pairs(engines: list[str], run, store: Path) -> list[Outcome]:
    return run(pair_matrix(engines))


def _pair_report(outcomes, engines: list[str], out: Path) -> Path:
    from .reports.pairs import write_pair_report

    return write_pair_report(outcomes, engines, out)


#: suite name -> (suite(engines, run, store) -> outcomes, where ``run(cells)`` runs a matrix with
#: the suite's options (a suite may run several matrices, each built from the last's outcomes);
#: writer(outcomes, engines, out) -> report path)
SUITES = {"pairs": (_pairs, _pair_report)}
from .packing_suite import PACKING_SUITES  # noqa: E402  (it imports Cell from here lazily)

SUITES.update(PACKING_SUITES)

#: the default suite: what a first look runs, each part a suite of its own, reported in a sub-folder
QUICK_PARTS = ("pairs", "packings-smoke")


def _quick(engines: list[str], run, store: Path) -> list[tuple[str, list[Outcome]]]:
    return [(part, SUITES[part][0](engines, run, store)) for part in QUICK_PARTS]


def _quick_report(parts, engines: list[str], out: Path) -> Path:
    from .reports.index import write_index

    return write_index([(part, SUITES[part][1](outcomes, engines, Path(out) / part)) for part, outcomes in parts],
                       out)


SUITES["quick"] = (_quick, _quick_report)
