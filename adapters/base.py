"""What every engine adapter is: capabilities, discovery, pure translation, execution, reading.

An adapter is split the way ASE splits calculators: a *translation* (scenario -> files; pure, no
engine needed, golden-file testable), an *engine profile* (where the binary is, its argv and
version) and a *reader* (engine output -> :class:`Results`). :func:`execute` is the one place
that starts an engine process: argv list, ``cwd``, timeout, logs to files, wall time recorded.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, ClassVar, Literal

from ..scenarios import Scenario
from ..status import Status
from .costs import UNKNOWN_COST, EngineCost  # noqa: F401 (part of the adapter API)
from .mpi import private_session
from .results import Results

Level = Literal["exact", "approximated", "unsupported"]


@dataclass(frozen=True)
class Support:
    """How an engine supports one scenario feature."""

    level: Level
    reason: str = ""

    def __str__(self) -> str:
        return self.level if not self.reason else f"{self.level}: {self.reason}"


EXACT = Support("exact")


#: the plot style of an engine that declares none
DEFAULT_PLOT_STYLE = dict(color="k", marker="x")


@dataclass(frozen=True)
class Limit:
    """A bound an engine puts on a scene's values, declared once beside its capabilities.

    Features say *what* an engine can do; limits say for *which values*: LIGGGHTS' restitution
    range, LAMMPS' reach of `damping tsuji`, the moduli at which a deck switches LIGGGHTS'
    stiffness checks. :meth:`Adapter.check` applies them (so translation and the run matrix give
    the same "unsupported: why"), ``demxval validate --engines`` prints them for a scene, and
    ``demxval engines --markdown`` tabulates them (docs/capabilities.md).

    Attributes
    ----------
    name : str
        Short identifier (``restitution``, ``stiffness_switches``...).
    field : str
        The scenario field it bounds, as in docs/scenario-format.md.
    allowed : str
        What the engine takes, with the numbers (``0.05 < e <= 1``).
    level : {"unsupported", "approximated", "note"}
        What happens outside: the engine refuses, runs an approximation, or it runs as asked and the
        note says how (a switch the deck emits, what the engine gives at e = 0).
    reason : str
        Why, and what the engine gives there.
    outside : callable
        ``outside(scenario) -> str | None``: the scene's offending values in words, None inside.
    """

    name: str
    field: str
    allowed: str
    level: Literal["unsupported", "approximated", "note"]
    reason: str
    outside: Callable[[Scenario], str | None]

    def applies(self, scenario: Scenario) -> str | None:
        """The offending values of ``scenario`` (None when it is inside the limit)."""
        return self.outside(scenario)


@dataclass(frozen=True)
class Assessment:
    """What an engine will do with one scene, feature by feature and limit by limit (nothing started)."""

    engine: str
    features: dict[str, Support]
    #: limit -> the scene's values outside it (only the limits the scene reaches)
    limits: dict[str, tuple[Limit, str]]

    @property
    def unsupported(self) -> list[str]:
        """Features it lacks and limits it refuses, each with why: the "unsupported: ..." message."""
        bad = [f for f, s in self.features.items() if s.level == "unsupported"]
        return bad + [f"{lim.field} ({values}: {lim.reason})" for lim, values in self.limits.values()
                      if lim.level == "unsupported"]

    @property
    def approximated(self) -> dict[str, Support]:
        """Approximated features and limits (a limit as ``limit.<name>``), to flag beside the numbers."""
        out = {f: s for f, s in self.features.items() if s.level == "approximated"}
        out.update({f"limit.{name}": Support("approximated", f"{values}: {lim.reason}")
                    for name, (lim, values) in self.limits.items() if lim.level == "approximated"})
        return out

    @property
    def notes(self) -> dict[str, str]:
        """Notes of the limits the scene reaches that the engine runs as asked (what it does there)."""
        return {f"limit.{name}": f"{values}: {lim.reason}" for name, (lim, values) in self.limits.items()
                if lim.level == "note"}


@dataclass(frozen=True)
class EngineInfo:
    """Result of engine discovery: the command to start it and its version, or why not."""

    name: str
    argv: tuple[str, ...] = ()
    version: str = ""
    missing: str = ""  # non-empty: not usable, and how to install it

    @property
    def available(self) -> bool:
        return not self.missing


@dataclass(frozen=True)
class Job:
    """Everything an engine needs for one run: files to write and the argv to start it.

    ``argv`` is relative to the job folder and starts with the placeholder ``"{engine}"``, which
    :func:`execute` replaces by the discovered engine command.
    """

    engine: str
    files: dict[str, str]
    argv: tuple[str, ...]
    outputs: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)


@dataclass
class RunRecord:
    """What happened when a job ran."""

    engine: str
    status: Status
    workdir: str = ""
    argv: list[str] = field(default_factory=list)
    version: str = ""
    returncode: int | None = None
    wall_time: float = 0.0
    steps: int = 0
    message: str = ""
    log_tail: str = ""
    #: the engine's own time in its time-stepping loop [s] (None: not reported); the rest of
    #: ``wall_time`` is start-up (reading, setting up, writing)
    loop_time: float | None = None
    #: warnings of the health checks (:mod:`demxval.metrics.health`) that do not stop a run
    flags: list[str] = field(default_factory=list)

    def __post_init__(self):
        # a stored record.json holds the status as its word: read back as the one vocabulary
        self.status = Status(self.status)

    def to_json(self) -> dict:
        return asdict(self) | {"status": self.status.value}


@dataclass(frozen=True)
class EngineEvent:
    """Something an engine said about its own run: a blow-up it detected, or a warning.

    Attributes
    ----------
    kind : str
        Short name ("lost atoms", "dangerous builds", "left the domain", "warning", ...).
    message : str
        What the engine said, in a sentence.
    step : int or None
        The first step at which it happened, when the engine's output tells.
    blow_up : bool
        True when the run cannot be trusted at all (atoms lost, particles out of the box).
    """

    kind: str
    message: str
    step: int | None = None
    blow_up: bool = False


class AdapterError(RuntimeError):
    """Base of the adapters' errors."""


class UnsupportedFeatures(AdapterError):
    """The scene uses features the engine cannot do; nothing was written or started."""

    def __init__(self, engine: str, features: list[str]):
        self.engine, self.features = engine, features
        super().__init__(f"unsupported: {', '.join(features)}")


class ReadError(AdapterError):
    """Engine output missing or not in the expected form."""


def tail(path: Path, lines: int = 30) -> str:
    """Last ``lines`` lines of a text file ('' if it does not exist)."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except FileNotFoundError:
        return ""


class Adapter:
    """Base class: subclasses fill the class attributes and the four hooks.

    Everything the harness knows of an engine is here (docs/adding-an-engine.md): what it can do
    (:attr:`capabilities`, :attr:`limits`), how to find and install it (:attr:`env_var`,
    :attr:`install_hint`), how it uses more than one core (:attr:`parallelism`), what it costs
    (:attr:`cost`) and how the reports draw it (:attr:`plot_style`).
    """

    name: ClassVar[str]
    #: feature -> support; a feature not listed is unsupported
    capabilities: ClassVar[dict[str, Support]]
    #: bounds on the scene's values (see :class:`Limit`), checked with the features
    limits: ClassVar[tuple[Limit, ...]] = ()
    #: environment variable that overrides discovery with a command (split on spaces)
    env_var: ClassVar[str]
    #: how to install the engine, in the "not installed" message of discovery (and so of a skipped test)
    install_hint: ClassVar[str]
    #: how a run uses more than one core: "mpi" (ranks under mpirun), "openmp" (threads) or None (one core)
    parallelism: ClassVar[str | None] = None
    #: startup and rate on one core, measured (:mod:`demxval.cost` calibrates on the store's runs first)
    cost: ClassVar[EngineCost] = UNKNOWN_COST
    #: matplotlib keywords that draw this engine in every plot of every report (colour, marker)
    plot_style: ClassVar[dict] = DEFAULT_PLOT_STYLE
    #: the parts of the first look (the default report, demxval.studies.quick) this engine runs, None: all; an
    #: engine too slow for the rest says why in :attr:`first_look_reason` (the index shows it)
    first_look: ClassVar[tuple[str, ...] | None] = None
    first_look_reason: ClassVar[str] = ""
    #: bump when a translation changes the numbers an engine produces
    adapter_version: ClassVar[str] = "1"
    #: named alternative translations (e.g. "native_damping": the engine's own restitution input)
    variants: ClassVar[dict[str, str]] = {}

    # ---- capability negotiation
    def support(self, feature: str) -> Support:
        """Support level of one feature."""
        return self.capabilities.get(feature, Support("unsupported", "not implemented"))

    def supports(self, feature: str) -> bool:
        """True when the engine runs ``feature``, exactly or approximated."""
        return self.support(feature).level != "unsupported"

    def assess(self, scenario: Scenario) -> Assessment:
        """Every feature the scene uses with its support, and every limit it reaches (never raises)."""
        features = {f: self.support(f) for f in sorted(scenario.features())}
        reached = {}
        for lim in self.limits:
            values = lim.applies(scenario)
            if values:
                reached[lim.name] = (lim, values)
        return Assessment(self.name, features, reached)

    def check(self, scenario: Scenario) -> dict[str, Support]:
        """Raise :class:`UnsupportedFeatures` if the scene needs a missing feature or is outside a
        limit the engine refuses (:attr:`limits`).

        Returns the approximated features and limits the scene reaches (name -> support), to be
        flagged beside every number they affect.
        """
        found = self.assess(scenario)
        if found.unsupported:
            raise UnsupportedFeatures(self.name, found.unsupported)
        return found.approximated

    # ---- discovery
    def discover(self) -> EngineInfo:
        """Find the engine: ``$<env_var>`` first, then the default command on PATH."""
        override = os.environ.get(self.env_var)
        argv = override.split() if override else self.default_argv()
        if not argv or shutil.which(argv[0]) is None:
            where = f"${self.env_var}={override!r}" if override else f"{argv[0] if argv else '?'!r} on PATH"
            return EngineInfo(self.name, missing=f"not installed ({where} not found): {self.install_hint}")
        try:
            version = self.probe_version(tuple(argv))
        except (OSError, subprocess.SubprocessError, AdapterError) as exc:
            return EngineInfo(self.name, tuple(argv), missing=f"found but unusable ({exc}): {self.install_hint}")
        return EngineInfo(self.name, tuple(argv), version)

    def default_argv(self) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def probe_version(self, argv: tuple[str, ...]) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- translation and reading
    def translate(self, scenario: Scenario, variant: str | None = None, *, checked: bool = False) -> Job:
        """Check capabilities, then build the job (pure: writes nothing).

        ``variant`` names one of :attr:`variants`; ``None`` is the harness's own mapping. ``checked``:
        the caller has already run :meth:`check` on this scene (a run prepared by
        :func:`demxval.runner.prepare`, whose check its key trusts), so it is not run again.
        """
        if not checked:
            self.check(scenario)
        if variant is not None and variant not in self.variants:
            raise ValueError(f"{self.name} has no variant {variant!r}; it has: {sorted(self.variants) or 'none'}")
        return self.write_inputs(scenario, variant=variant)

    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:  # pragma: no cover - abstract
        """The job of ``scenario`` (pure: writes nothing), in ``variant`` (one of :attr:`variants`,
        already checked; None: the harness's own mapping). The scene's features and limits are
        checked by :meth:`translate` (or by the harness, once per run), not here."""
        raise NotImplementedError

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:  # pragma: no cover
        raise NotImplementedError

    def log_events(self, scenario: Scenario, workdir: Path) -> list[EngineEvent]:
        """What the engine reported about its run in its own output (default: nothing); never raises
        for missing or garbled output (a run that wrote nothing has nothing to say)."""
        return []


def write_job(job: Job, workdir: Path) -> None:
    """Write a job's files into ``workdir`` (created if needed)."""
    workdir.mkdir(parents=True, exist_ok=True)
    for name, text in job.files.items():
        (workdir / name).write_text(text)


#: prctl option: the signal the kernel sends this process when the thread that started it ends
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the engine's process, before exec: be killed if the harness dies (even by SIGKILL).

    The engine runs in its own session (so a timeout kills its whole group), which also takes it
    out of the reach of a Ctrl-C or a kill of the harness's group; without this an engine whose
    harness was killed -9 runs to its end. Linux only; elsewhere a no-op.
    """
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _wait(proc: subprocess.Popen, timeout: float) -> tuple[int, bool]:
    """Wait for the engine (blocking: ``Popen.wait(timeout)`` polls, waking up to 50 ms after the
    engine has exited); a timer kills its process group at ``timeout``. Returns (exit code, timed out)."""
    fired = threading.Event()

    def kill():
        fired.set()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:  # it has just exited
            pass

    timer = threading.Timer(timeout, kill)
    timer.daemon = True
    timer.start()
    try:
        code = proc.wait()
    finally:
        timer.cancel()
    return code, fired.is_set()


def execute(job: Job, info: EngineInfo, workdir: Path, timeout: float = 600.0) -> RunRecord:
    """Write the job and run the engine in ``workdir``; never raises for engine failures.

    stdout and stderr go to ``stdout.log`` and ``stderr.log``; on a non-zero exit or a timeout
    the record carries the status and the tail of the logs.
    """
    workdir = Path(workdir)
    write_job(job, workdir)
    argv = [a for part in job.argv for a in (info.argv if part == "{engine}" else (part,))]
    rec = RunRecord(job.engine, Status.OK, str(workdir), argv, info.version)
    t0 = time.perf_counter()
    with open(workdir / "stdout.log", "wb") as out, open(workdir / "stderr.log", "wb") as err, \
            private_session(job.env) as job_env:
        try:
            proc = subprocess.Popen(argv, cwd=workdir, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                    env={**os.environ, **job_env}, start_new_session=True,
                                    preexec_fn=_die_with_parent)
        except OSError as exc:
            rec.status, rec.message = Status.FAILED, f"could not start {argv[0]!r}: {exc}"
            return rec
        rec.returncode, timed_out = _wait(proc, timeout)
        if timed_out:
            rec.status, rec.message = Status.TIMEOUT, f"killed after {timeout:g} s"
    rec.wall_time = time.perf_counter() - t0
    if rec.status == Status.OK and rec.returncode != 0:
        rec.status, rec.message = Status.FAILED, f"exit code {rec.returncode}"
    if rec.status != Status.OK:
        rec.log_tail = "\n".join(filter(None, [tail(workdir / "stdout.log"), tail(workdir / "stderr.log")]))
    (workdir / "record.json").write_text(json.dumps(rec.to_json(), indent=1))
    return rec
