"""Execution backends behind one interface: serial (in-process), a local process pool, Dask.

The unit of work is :func:`run_task`, a picklable module-level function of plain values (the
scenario's canonical JSON, engine, variant, store path, timeout...) that runs one engine job into
the store and returns a small dict (key, record, timings); the parent takes the results from the
store, so nothing big crosses a process boundary. On this machine (serial, pool) the task carries
the harness's prepared cell (:class:`demxval.runner.Prepared`: the validated scene, its key), which
the worker trusts: the scene is validated once per run, in the harness. A Dask worker may be another
machine with another environment, so it validates the scene again and checks the key. Cores are accounted per run: a backend has a
``capacity`` in cores (serial and pool: ``workers x cores_per_run``) that the dispatcher never
exceeds; Dask accounts them itself through the worker resource ``cores``.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field

from .status import Status

BACKENDS = ("serial", "pool", "dask")
#: prefix of a worker's stdout lines that carry a message for the pool (demxval/worker.py)
RESULT = "DEMXVAL-RESULT "
#: seconds to wait for a Dask scheduler to answer before giving up
CONNECT_TIMEOUT = 10.0


class BackendError(RuntimeError):
    """A backend that cannot start (bad core counts, a scheduler that does not answer...)."""


@dataclass(frozen=True)
class Task:
    """One engine run to do, in plain picklable values."""

    scenario_json: str
    engine: str
    variant: str | None
    store: str
    timeout: float
    stage: str = "run"
    upstream: tuple[str, ...] = ()
    cores: int = 1
    expected_key: str = ""
    context: dict = field(default_factory=dict)
    #: the harness's engine discovery (argv, version): a worker on the same machine and
    #: environment may take it instead of starting the engine to ask its version again
    engine_found: tuple = ()
    #: the harness's prepared cell (:class:`demxval.runner.Prepared`), for a worker that trusts it
    prepared: object = None

    def kwargs(self) -> dict:
        """The arguments of :func:`run_task` in plain values (without the prepared cell)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "prepared"}


def run_task(scenario_json: str, engine: str, variant: str | None, store: str, timeout: float,
             stage: str = "run", upstream: tuple[str, ...] = (), cores: int = 1, expected_key: str = "",
             context: dict | None = None, engine_found: tuple = (), prepared=None, local: bool = False) -> dict:
    """Run one scene on one engine into ``store`` (reusing a complete run); never raises.

    ``prepared`` is the harness's prepared cell (:class:`demxval.runner.Prepared`), trusted as it is
    (a worker of this machine: serial, pool); without it (Dask) the scene is validated from
    ``scenario_json`` and prepared here, and a key other than ``expected_key`` is a failed run.
    ``local`` (the harness's own process) returns the record and results as objects.

    Returns
    -------
    dict
        ``key``, ``record`` (RunRecord as JSON; the object itself if ``local``), ``launched`` (an
        engine was started), ``timings`` [s], ``worker`` (host:pid), and if ``local`` ``results``.
    """
    from .runner import execute_run
    from .store import RECORD, RunStore, read_json

    t0 = time.perf_counter()
    if engine_found:
        seed_discovery(engine, *engine_found)
    out = {"key": expected_key, "launched": False, "reused": False, "timings": {},
           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    as_sent = (lambda rec: rec) if local else (lambda rec: rec.to_json())
    try:
        prep = prepared if prepared is not None else _prepared_here(scenario_json, engine, variant, stage, upstream)
        if isinstance(prep, dict):  # stopped early, or a key that is not the harness's
            return {**out, "record": prep}
        if expected_key and prep.key != expected_key:
            return {**out, "record": _other_key(prep, expected_key, out["worker"])}
        rs = RunStore(store)
        if rs.is_complete(rs.folder(prep.identity), prep.key):  # another harness finished it meanwhile
            return {**out, "key": prep.key, "reused": True, "record": read_json(rs.folder(prep.identity) / RECORD)}
        record, results, _, timings = execute_run(prep, rs, timeout=timeout, cores=cores, context=context)
        done = {**out, "key": prep.key, "record": as_sent(record), "launched": True,
                "timings": {**timings, "task": time.perf_counter() - t0}}
        return {**done, "results": results} if local else done
    except Exception as exc:  # noqa: BLE001 - one broken run must not stop the matrix
        msg = f"harness error in the worker: {type(exc).__name__}: {exc}"
        return {**out, "record": {"engine": engine, "status": Status.FAILED, "message": msg,
                                  "log_tail": traceback.format_exc(limit=8)}}


def _prepared_here(scenario_json: str, engine: str, variant, stage: str, upstream):
    """The cell validated and prepared by this worker (one that may differ from the harness); the
    early record as JSON if it stops here."""
    import json

    from .runner import prepare
    from .scenarios import scenario_from_dict

    prep = prepare(scenario_from_dict(json.loads(scenario_json), "<task>"), engine, variant, stage=stage,
                   upstream=tuple(upstream))
    return prep.early.to_json() if prep.early is not None else prep


def _other_key(prep, expected_key: str, worker: str) -> dict:
    from .runner import RunRecord

    msg = (f"this worker ({worker}) computes key {prep.key}, the harness {expected_key}: "
           f"its {prep.engine} ({prep.identity.engine_version}) or demxval differs from the harness's")
    return RunRecord(prep.engine, Status.FAILED, version=prep.identity.engine_version, message=msg).to_json()


def pack_prepared(prep) -> str:
    """A prepared cell as text for a pool worker's JSON line: pickled (a worker this harness started,
    of the same environment: it unpickles what its harness pickled), so it is not validated again."""
    import base64
    import pickle

    return base64.b64encode(pickle.dumps(prep, protocol=pickle.HIGHEST_PROTOCOL)).decode("ascii")


def unpack_prepared(text: str):
    """:func:`pack_prepared` undone (in the pool worker)."""
    import base64
    import pickle

    return pickle.loads(base64.b64decode(text))


def seed_discovery(engine: str, argv, version: str) -> None:
    """Take the harness's discovery of ``engine`` (same machine, same environment)."""
    from .adapters import get_adapter
    from .adapters.base import EngineInfo
    from .runner import _DISCOVERED

    cache = (engine, os.environ.get(get_adapter(engine).env_var))
    _DISCOVERED.setdefault(cache, EngineInfo(engine, tuple(argv), version))


# ----------------------------------------------------------------------------- orphan guard
_GUARD: list[threading.Thread] = []


def guard_orphans(poll: float = 0.5) -> None:
    """In a worker process: when the harness dies (kill -9), kill this worker's engines and exit.

    Engines run in their own session, so they would otherwise run on, unseen, to the end.
    """
    if _GUARD:
        return
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(poll)
        _kill_descendants()
        os._exit(70)

    _GUARD.append(threading.Thread(target=watch, name="demxval-orphan-guard", daemon=True))
    _GUARD[0].start()


def _kill_descendants() -> None:
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with distributed
        return
    for child in psutil.Process().children(recursive=True):
        try:
            child.send_signal(signal.SIGKILL)
        except psutil.Error:
            pass


def kill_engines_under(root) -> list[int]:
    """Kill this process's descendants whose working folder is under ``root`` (engines in the
    store); returns their pids."""
    try:
        import psutil
    except ImportError:  # pragma: no cover
        return []
    root = os.path.realpath(root)
    killed = []
    for child in psutil.Process().children(recursive=True):
        try:
            if os.path.realpath(child.cwd()).startswith(root + os.sep):
                child.send_signal(signal.SIGKILL)
                killed.append(child.pid)
        except psutil.Error:
            pass
    return killed


# ----------------------------------------------------------------------------- backends
def machine_cores() -> int:
    """Cores this process may use (its CPU affinity; os.cpu_count() where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Backend:
    """The interface: submit tasks, wait for some to finish, take their results, close."""

    name = "backend"
    #: cores the dispatcher may keep busy at once (None: the backend accounts cores itself)
    capacity: int | None = None
    #: how many runs at once (for the display and the wall-time estimate)
    slots: int = 1

    def submit(self, task: Task):
        raise NotImplementedError

    def wait(self, handles: list, timeout: float) -> list:
        """The handles among ``handles`` that have finished (waiting up to ``timeout`` s for one)."""
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def result(self, handle) -> dict:
        return handle.result()

    def describe(self) -> str:
        return f"{self.name}: {self.slots} run(s) at once"

    def close(self) -> None:
        pass

    def prepare(self, runs: int) -> None:
        """Called before ``runs`` runs are submitted (a :class:`SharedBackend` starts here)."""

    def abort(self, root) -> None:
        """Stop now: kill the engines this process (and its workers) started under ``root``."""
        kill_engines_under(root)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SerialBackend(Backend):
    """One run at a time, in this process (a helper thread, so the display keeps moving)."""

    name = "serial"

    def __init__(self, cores_per_run: int = 1):
        self.capacity, self.slots = cores_per_run, 1
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="demxval-serial")

    def submit(self, task: Task):
        return self._pool.submit(run_task, **{**task.kwargs(), "context": {**task.context, "backend": self.name}},
                                 prepared=task.prepared, local=True)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self, root) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        kill_engines_under(root)


class PoolBackend(Backend):
    """Worker processes on this machine (``python -m demxval.worker``): ``workers`` runs of
    ``cores_per_run`` cores at once.

    ``capacity`` (workers x cores_per_run) processes are kept, so that runs of engines that use
    one core only can fill the cores a many-core run would take. A worker that dies is replaced
    and its run reported failed. Worker stderr goes to ``log_dir/worker-<n>.log`` if given.
    """

    name = "pool"

    def __init__(self, workers: int, cores_per_run: int = 1, log_dir: str | os.PathLike | None = None):
        self.slots, self.capacity = workers, workers * cores_per_run
        self.log_dir = log_dir
        self._lock = threading.Lock()
        self._idle: list[_Worker] = []
        self._queue: list[tuple[cf.Future, dict]] = []
        self._workers: list[_Worker] = []
        self._closed = False
        for n in range(self.capacity):
            self._workers.append(self._start(n))

    def _start(self, n: int) -> "_Worker":
        w = _Worker(n, self.log_dir, self._on_result, self._on_exit)
        self._idle.append(w)
        return w

    def submit(self, task: Task):
        fut: cf.Future = cf.Future()
        kwargs = {**task.kwargs(), "context": {**task.context, "backend": self.name}, "upstream": list(task.upstream),
                  "engine_found": list(task.engine_found)}
        if task.prepared is not None:  # the worker takes the harness's validated scene and key
            kwargs.update(scenario_json="", prepared=pack_prepared(task.prepared))
        with self._lock:
            self._queue.append((fut, kwargs))
            self._assign()
        return fut

    def _assign(self) -> None:  # with the lock held
        while self._queue and self._idle:
            w = self._idle.pop(0)
            fut, kwargs = self._queue.pop(0)
            fut.set_running_or_notify_cancel()
            w.send(fut, kwargs)

    def _on_result(self, w: "_Worker") -> None:
        with self._lock:
            self._idle.append(w)
            self._assign()

    def _on_exit(self, w: "_Worker") -> None:
        with self._lock:
            if w in self._idle:
                self._idle.remove(w)
            if not self._closed and w.n < len(self._workers):
                self._workers[w.n] = self._start(w.n)
                self._assign()

    def result(self, handle) -> dict:
        try:
            return handle.result()
        except Exception as exc:  # noqa: BLE001 - a worker that died mid-run: a failed run
            return {"key": "", "launched": True, "timings": {}, "worker": "?",
                    "record": {"engine": "?", "status": Status.FAILED, "message": f"pool worker died: {exc}"}}

    def describe(self) -> str:
        return f"pool: {self.slots} run(s) at once, {self.capacity} core(s), {len(self._workers)} worker process(es)"

    def close(self) -> None:
        with self._lock:
            self._closed = True
            for fut, _ in self._queue:
                fut.cancel()
            self._queue.clear()
        for w in self._workers:
            w.stop()


class _Worker:
    """One ``python -m demxval.worker`` process and the thread that reads its results."""

    def __init__(self, n: int, log_dir, on_result, on_exit):
        import subprocess

        self.n, self.on_result, self.on_exit = n, on_result, on_exit
        self.current: cf.Future | None = None
        err = None
        if log_dir is not None:
            os.makedirs(log_dir, exist_ok=True)
            err = open(os.path.join(log_dir, f"worker-{n}.log"), "a")
        self.proc = subprocess.Popen([sys.executable, "-m", "demxval.worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=err, text=True, bufsize=1)
        if err is not None:
            err.close()
        self.thread = threading.Thread(target=self._read, name=f"demxval-pool-{n}", daemon=True)
        self.thread.start()

    def send(self, fut: cf.Future, kwargs: dict) -> None:
        import json

        self.current = fut
        try:
            self.proc.stdin.write(json.dumps({"id": self.n, "kwargs": kwargs}) + "\n")
            self.proc.stdin.flush()
        except OSError as exc:
            self.current = None
            fut.set_exception(exc)

    def _read(self) -> None:
        import json

        for line in self.proc.stdout:
            if not line.startswith(RESULT):
                continue
            msg = json.loads(line[len(RESULT):])
            if "result" in msg and self.current is not None:
                fut, self.current = self.current, None
                fut.set_result(msg["result"])
                self.on_result(self)
        code = self.proc.wait()
        if self.current is not None:
            self.current.set_exception(RuntimeError(f"worker process exited with code {code}"))
            self.current = None
        self.on_exit(self)

    def stop(self) -> None:
        """Close stdin (the worker exits, killing any engine it runs) and reap it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except Exception:  # noqa: BLE001
            self.proc.kill()
            self.proc.wait()


class DaskBackend(Backend):
    """Dask distributed: a scheduler at ``address`` (e.g. one dask-jobqueue started) or a LocalCluster.

    Each task asks for the worker resource ``cores`` = its cores, so a worker started with
    ``--resources cores=N`` never runs more than N cores of engines. Workers that advertise no
    ``cores`` run one task per worker thread (with a warning if runs want more than one core).
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int | None = None, cores_per_run: int = 1,
                 warn=print):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - a declared dependency
            raise BackendError(f"the dask backend needs distributed: pip install 'dask[distributed]' ({exc})") from None
        self.cluster, self.address = None, address
        if address is None:
            n = workers or max(1, machine_cores() // cores_per_run)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=cores_per_run, processes=True,
                                        host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                                        resources={"cores": cores_per_run})
            self.client = Client(self.cluster)
        else:
            self.client = _connect(Client, address)
        workers_info = self.client.scheduler_info().get("workers", {})
        if not workers_info and self.cluster is None:
            self.close()
            raise BackendError(f"the Dask scheduler at {address} has no workers; start some "
                               f"(dask worker {address} --resources cores=N) and try again")
        self.slots = max(1, sum(w.get("nthreads", 1) for w in workers_info.values()) // max(1, cores_per_run))
        self.use_resources = bool(workers_info) and all("cores" in w.get("resources", {})
                                                        for w in workers_info.values())
        if not self.use_resources and cores_per_run > 1:
            warn(f"warning: the Dask workers at {address} advertise no 'cores' resource, so runs of "
                 f"{cores_per_run} cores are not accounted; start them with --resources cores=N")

    def submit(self, task: Task):
        context = {**task.context, "backend": self.name, "orphan_guard": self.cluster is not None}
        kw = {**task.kwargs(), "context": context, "engine_found": ()}  # workers may be other machines
        extra = {"resources": {"cores": task.cores}} if self.use_resources else {}
        return self.client.submit(_dask_task, **kw, pure=False, key=f"demxval-run-{task.expected_key}-{time.time_ns()}",
                                  **extra)

    def wait(self, handles: list, timeout: float) -> list:
        from distributed import wait

        try:
            wait(handles, timeout=timeout, return_when="FIRST_COMPLETED")
        except (TimeoutError, cf.TimeoutError):
            pass
        return [h for h in handles if h.done()]

    def result(self, handle) -> dict:
        try:
            return handle.result()
        except Exception as exc:  # noqa: BLE001 - a worker lost for good: a failed run
            return {"key": "", "launched": False, "timings": {}, "worker": "?",
                    "record": {"engine": "?", "status": Status.FAILED, "message": f"dask task failed: {exc!r}"}}

    def describe(self) -> str:
        where = self.address or f"LocalCluster at {self.client.scheduler.address}"
        return f"dask: {where}, {self.slots} run(s) at once"

    def close(self) -> None:
        for obj in (getattr(self, "client", None), self.cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # noqa: BLE001 - closing must not hide the real error
                    pass


def _dask_task(**kwargs) -> dict:
    if kwargs.get("context", {}).get("orphan_guard"):
        guard_orphans()
    return run_task(**kwargs)


def _connect(client_cls, address: str):
    try:
        return client_cls(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise BackendError(f"the Dask scheduler at {address!r} did not answer within {CONNECT_TIMEOUT:g} s "
                           f"({type(exc).__name__}: {exc}); check --scheduler (e.g. tcp://host:8786)") from None


#: what --scheduler takes: a protocol (optional), a host name or address, a port (optional, default 8786)
SCHEDULER_ADDRESS = re.compile(r"(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_][A-Za-z0-9_.-]{0,252})"
                               r"(?::(?P<port>[0-9]{1,5}))?/?")


def check_backend_args(name: str = "pool", scheduler: str | None = None, workers: int | None = None,
                       cores_per_run: int = 1) -> str:
    """The backend name to use; :class:`BackendError` for bad arguments (before anything runs)."""
    if scheduler is not None:
        m = SCHEDULER_ADDRESS.fullmatch(scheduler)
        if m is None or not 0 < int(m["port"] or 8786) < 65536:
            raise BackendError(f"--scheduler {scheduler[:200]!r} is not a Dask scheduler address: write "
                               "[tcp://]HOST[:PORT], e.g. tcp://10.0.0.5:8786")
        if name not in ("dask", "pool"):
            raise BackendError(f"--scheduler is for the dask backend, not {name!r}")
        name = "dask"
    if name not in BACKENDS:
        raise BackendError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    cores = machine_cores()
    if cores_per_run is None or cores_per_run < 1:
        raise BackendError(f"--cores-per-run must be at least 1 (got {cores_per_run})")
    if workers is not None and workers < 1:
        raise BackendError(f"--workers must be at least 1 (got {workers})")
    if scheduler is not None:
        return name
    if cores_per_run > cores:
        raise BackendError(f"--cores-per-run {cores_per_run} exceeds this machine's {cores} core(s)")
    if name == "serial" and workers not in (None, 1):
        raise BackendError("the serial backend runs one run at a time: --workers must be 1 (or use --backend pool)")
    n = workers or max(1, cores // cores_per_run)
    if n * cores_per_run > cores:
        raise BackendError(f"--workers {n} x --cores-per-run {cores_per_run} = {n * cores_per_run} cores, "
                           f"but this machine has {cores}: lower --workers or --cores-per-run")
    return name


class SharedBackend(Backend):
    """One backend for the matrices of a study, started when a matrix first has runs to do and
    closed at the end: pool workers or a Dask LocalCluster start once, not once per matrix (1.5 s
    for two pool workers, 5-15 s for a LocalCluster), and not at all when every run is reused.

    Takes the arguments of :func:`make_backend` (checked here, before anything runs).
    """

    def __init__(self, name: str = "pool", *, scheduler: str | None = None, workers: int | None = None,
                 cores_per_run: int = 1, warn=None, log_dir: str | os.PathLike | None = None):
        self.kind = check_backend_args(name, scheduler, workers, cores_per_run)
        self.args = {"scheduler": scheduler, "workers": workers, "cores_per_run": cores_per_run, "warn": warn,
                     "log_dir": log_dir}
        self.name, self.be = f"shared {self.kind}", None
        n = workers or max(1, machine_cores() // cores_per_run)
        self.slots = self.most = 1 if self.kind == "serial" else n
        self.capacity = cores_per_run if self.kind == "serial" else (n * cores_per_run if self.kind == "pool" else None)

    def prepare(self, runs: int) -> None:
        """Start the backend for a matrix of ``runs`` runs to do: local workers no more than the runs
        (or than the slots asked for); a backend started smaller by an earlier matrix is restarted
        with more workers when this matrix has more runs (between matrices nothing is in flight),
        so one single-run matrix first does not leave the whole study on one worker."""
        local = self.kind != "serial" and self.args["scheduler"] is None
        workers = min(self.most, max(1, runs)) if local else self.args["workers"]
        if self.be is not None and local and self.be.slots < workers:
            self.be.close()
            self.be = None
        if self.be is None:
            self.be = make_backend(self.kind, **{**self.args, "workers": workers})
            self.slots, self.capacity = self.be.slots, self.be.capacity

    def submit(self, task: Task):
        return self.be.submit(task)

    def wait(self, handles: list, timeout: float) -> list:
        return self.be.wait(handles, timeout)

    def result(self, handle) -> dict:
        return self.be.result(handle)

    def describe(self) -> str:
        return self.be.describe() if self.be is not None else f"{self.kind} (not started)"

    def abort(self, root) -> None:
        if self.be is not None:
            self.be.abort(root)
        else:
            kill_engines_under(root)

    def close(self) -> None:
        if self.be is not None:
            self.be.close()


def make_backend(name: str = "pool", *, scheduler: str | None = None, workers: int | None = None,
                 cores_per_run: int = 1, warn=None, log_dir: str | os.PathLike | None = None) -> Backend:
    """Build a backend after checking its arguments; :class:`BackendError` before anything runs.

    Parameters
    ----------
    name : {"serial", "pool", "dask"}
    scheduler : str, optional
        Address of a running Dask scheduler (implies ``dask``); without it ``dask`` starts a
        LocalCluster on this machine.
    workers : int, optional
        Runs at once (pool processes, LocalCluster workers). Default: this machine's cores
        divided by ``cores_per_run``.
    cores_per_run : int
        Cores each run gets (MPI ranks for LIGGGHTS and LAMMPS, OpenMP threads for YADE).
    warn : callable, optional
        Where warnings go (default: stderr).
    log_dir : path, optional
        Folder for the pool workers' stderr.
    """
    warn = warn or (lambda msg: print(msg, file=sys.stderr))
    name = check_backend_args(name, scheduler, workers, cores_per_run)
    n = workers or max(1, machine_cores() // cores_per_run)
    if name == "serial":
        return SerialBackend(cores_per_run)
    if name == "pool":
        return PoolBackend(n, cores_per_run, log_dir)
    return DaskBackend(scheduler, workers, cores_per_run, warn=warn)
