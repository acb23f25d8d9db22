"""Progress of a run matrix (done / running / failed, elapsed, estimated) and of long single runs.

On a terminal one status line is redrawn in place, with finished runs printed above it; on
anything else (a pipe, a CI log) it degrades to plain lines: one per finished run and, every
``heartbeat`` seconds, one with the counters and the engine's own step counter of the runs in
progress (read from the dump or CSV the engine is writing).
"""

from __future__ import annotations

import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

MODES = ("tty", "lines", "quiet")
_TIMESTEP = re.compile(rb"ITEM: TIMESTEP\s*\n\s*(\d+)")
_LEADING_INT = re.compile(rb"^\s*(\d+)[,\s]")


def fmt_time(seconds: float | None) -> str:
    """``1h02m``, ``3m07s``, ``12.3s``; ``?`` for unknown."""
    if seconds is None or seconds != seconds or seconds < 0:
        return "?"
    if seconds < 60:
        return f"{seconds:.1f}s"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


# ----------------------------------------------------------------------------- step counters
def _tail(path: Path, size: int) -> bytes:
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        end = f.tell()
        f.seek(max(0, end - size))
        return f.read()


def last_step_in(path: Path, max_bytes: int = 4 << 20) -> int | None:
    """The last step an engine wrote to ``path``: a LAMMPS-style dump's last ``ITEM: TIMESTEP``,
    or the leading integer of a CSV's or log's last complete line."""
    try:
        if path.suffix == ".dump":
            size = 1 << 16
            while True:
                hits = _TIMESTEP.findall(_tail(path, size))
                if hits or size >= max_bytes or size >= path.stat().st_size:
                    return int(hits[-1]) if hits else None
                size *= 4
        lines = _tail(path, 1 << 14).splitlines()[:-1]  # the last line may be half-written
        for line in reversed(lines):
            m = _LEADING_INT.match(line)
            if m:
                return int(m.group(1))
    except OSError:
        pass
    return None


def current_step(engine: str, workdir: Path) -> int | None:
    """The step an engine run in ``workdir`` has reached (None if it cannot tell).

    An adapter may define ``current_step(workdir)``; otherwise the most recently written dump or
    CSV file in the folder is read.
    """
    try:
        from .adapters import get_adapter

        hook = getattr(get_adapter(engine), "current_step", None)
        if hook is not None:
            return hook(Path(workdir))
    except (ImportError, ValueError):
        pass
    try:
        files = [p for p in Path(workdir).iterdir() if p.suffix in (".dump", ".csv")]
    except OSError:
        return None
    for path in sorted(files, key=lambda p: p.stat().st_mtime, reverse=True):
        step = last_step_in(path)
        if step is not None:
            return step
    return None


# ----------------------------------------------------------------------------- the display
@dataclass
class Running:
    """A run submitted and not yet finished."""

    label: str
    engine: str
    final: Path  # its folder in the store once finished; attempts are <final>.partial-*
    n_steps: int
    estimate: float
    submitted: float
    started: float | None = None
    partial: Path | None = None
    #: the last step the engine reported (its dump or CSV), read by :meth:`MatrixProgress.status`
    step: int | None = None

    def running_for(self, now: float) -> float:
        """Seconds since this run's attempt started: from its partial folder's time_ns, else since first seen."""
        ns = _ns(self.partial.name) if self.partial is not None else 0
        if ns:
            return max(0.0, (time.time_ns() - ns) / 1e9)
        return now - self.started if self.started else 0.0

    def left(self, now: float, scale: float) -> float:
        """Seconds this run has left: at the rate it is going once it has reported a step (its time so far
        times the steps left over the steps done), else its estimate (scaled) less its time so far."""
        spent = self.running_for(now)
        if self.step and 0 < self.step <= self.n_steps:
            return spent * (self.n_steps - self.step) / self.step
        return max(0.0, self.estimate * scale - spent)


class MatrixProgress:
    """Counters and display for a matrix of ``total`` runs.

    Parameters
    ----------
    total : int
        Runs in the matrix (reused ones included).
    mode : {"tty", "lines", "quiet"}, optional
        Default: "tty" if ``stream`` is a terminal, else "lines".
    verbose : bool
        Also print reused runs, run folders and harness timings.
    slots : int
        Runs at once (for the estimate of the time left).
    heartbeat : float
        Seconds between status lines in "lines" mode.
    """

    def __init__(self, total: int, *, stream=None, mode: str | None = None, verbose: bool = False,
                 slots: int = 1, heartbeat: float = 30.0):
        self.stream = stream or sys.stderr
        self.mode = mode or ("tty" if _isatty(self.stream) else "lines")
        self.total, self.verbose, self.slots, self.heartbeat = total, verbose, max(1, slots), heartbeat
        # reused: every run found final in the store; reused_failed: those of them that failed (a stored
        # blow-up), so the summary never counts a reused failure as a negative number of new runs
        self.done = self.failed = self.reused = self.reused_failed = self.skipped = 0
        self.running: dict[str, Running] = {}
        self.waiting: dict[str, float] = {}
        self.t0 = time.perf_counter()
        self.t0_ns = time.time_ns()
        self._spent = self._estimated_done = 0.0
        self._last_beat, self._last_draw = self.t0, 0.0
        self._drawn = False

    # ---------------------------------------------------------------- events
    def note(self, line: str, always: bool = False) -> None:
        """Print a line above the status line (not in quiet mode unless ``always``)."""
        if self.mode == "quiet" and not always:
            return
        self._clear()
        print(line, file=self.stream, flush=True)
        self._draw(force=True)

    def queued(self, key: str, estimate: float) -> None:
        """A run that will start when cores are free: its estimate [s] counts in the time left."""
        self.waiting[key] = estimate

    def submitted(self, key: str, run: Running) -> None:
        self.waiting.pop(key, None)
        self.running[key] = run

    def finished(self, key: str, line: str, *, ok: bool, reused: bool, wall: float = 0.0,
                 skipped: bool = False) -> None:
        """A run has finished, was found complete in the store (``reused``) or cannot run here
        (``skipped``: engine not installed, scene unsupported)."""
        run = self.running.pop(key, None)
        self.done += 1
        self.failed += 0 if ok or skipped else 1
        self.reused += 1 if reused else 0
        self.reused_failed += 1 if reused and not ok and not skipped else 0
        self.skipped += 1 if skipped else 0
        if run is not None and not reused and ok:
            self._spent += wall
            self._estimated_done += run.estimate
        quiet_kind = reused or skipped
        show = (not ok and not skipped) or (self.mode != "quiet" and (not quiet_kind or self.verbose))
        if show:
            width = len(str(self.total))
            self.note(f"[{self.done:{width}d}/{self.total} {fmt_time(self.elapsed)}] {line}", always=not ok)
        self.tick()

    # ---------------------------------------------------------------- periodic
    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def in_progress(self) -> list[tuple[str, Running]]:
        """Runs with an attempt folder of this matrix in the store (i.e. started, not queued)."""
        seen: dict[Path, list[str]] = {}
        out = []
        for key, run in self.running.items():
            names = seen.setdefault(run.final.parent, _listdir(run.final.parent))
            mine = [n for n in names if n.startswith(run.final.name + ".partial-") and _ns(n) >= self.t0_ns]
            if mine:
                run.partial = run.final.parent / max(mine, key=_ns)
                run.started = run.started or time.perf_counter()
                out.append((key, run))
        return out

    def remaining(self) -> float | None:
        """Estimated seconds to the end: a running run at the rate it is going once it has reported a step
        (:meth:`Running.left`), else its estimate; the runs waiting by their estimates; estimates scaled by
        what finished runs really took against theirs."""
        if not self.running and not self.waiting:
            return 0.0
        scale = self._spent / self._estimated_done if self._estimated_done > 0 else 1.0
        now = time.perf_counter()
        left = sum(r.left(now, scale) for r in self.running.values())
        return (left + scale * sum(self.waiting.values())) / self.slots

    def status(self) -> str:
        """The one-line summary: counters, elapsed, estimated, the longest run's step counter."""
        active = self.in_progress()
        for _, run in active:  # the steps each run reports: its time left follows them (remaining)
            run.step = current_step(run.engine, run.partial)
        ok = self.done - self.failed - self.skipped
        parts = [f"[{self.done}/{self.total}] ok {ok} (reused {self.reused - self.reused_failed}) failed {self.failed} "
                 f"running {len(active)}",
                 f"{fmt_time(self.elapsed)} elapsed, ~{fmt_time(self.remaining())} left"]
        if active:
            key, run = min(active, key=lambda kr: kr[1].started or 0.0)
            step = run.step
            where = f"{' '.join(run.label.split())} {key[:8]}"
            if step is not None and run.n_steps:
                where += f" step {step}/{run.n_steps} ({100 * step / run.n_steps:.0f}%)"
            parts.append(where)
        return " | ".join(parts)

    def tick(self) -> None:
        """Redraw (terminal) or print a heartbeat line (plain output) when due."""
        now = time.perf_counter()
        if self.mode == "tty":
            self._draw()
        elif self.mode == "lines" and now - self._last_beat >= self.heartbeat and self.running:
            self._last_beat = now
            print(self.status(), file=self.stream, flush=True)

    def close(self) -> str:
        """Clear the status line; returns the final summary line (printed unless quiet)."""
        self._clear()
        ok = self.done - self.failed - self.skipped
        reused_ok = self.reused - self.reused_failed
        failed = f"{self.failed} failed"
        if self.reused_failed:
            failed += f" ({self.reused_failed} reused from the store)"
        line = (f"{self.done}/{self.total} runs: {ok} ok ({reused_ok} reused from the store, {ok - reused_ok} "
                f"new), {failed}, {self.skipped} not run here (engine missing or scene unsupported), "
                f"{fmt_time(self.elapsed)}")
        if self.mode != "quiet":
            print(line, file=self.stream, flush=True)
        return line

    # ---------------------------------------------------------------- drawing
    def _draw(self, force: bool = False) -> None:
        if self.mode != "tty":
            return
        now = time.perf_counter()
        if not force and now - self._last_draw < 0.2:
            return
        self._last_draw = now
        width = _width(self.stream)
        self.stream.write("\r\x1b[2K" + self.status()[: width - 1])
        self.stream.flush()
        self._drawn = True

    def _clear(self) -> None:
        if self.mode == "tty" and self._drawn:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._drawn = False


def _isatty(stream) -> bool:
    try:
        return stream.isatty() and os.environ.get("TERM") != "dumb"
    except (AttributeError, ValueError):
        return False


def _width(stream) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 120


def _listdir(path: Path) -> list[str]:
    try:
        return os.listdir(path)
    except OSError:
        return []


def _ns(name: str) -> int:
    """The time_ns at the end of a partial folder's name (0 if none)."""
    tail = name.rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else 0
