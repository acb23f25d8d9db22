"""The run store: one folder per run named by its content key, atomic completion, list/show/prune.

Layout: ``<root>/<engine>/<scenario name>-<key>/`` (folders whose name starts with a dot hold no
runs: ``.derived/`` keeps values computed from runs, :mod:`demxval.derived`; ``.logs/`` the pool
workers' stderr). A run is written into a sibling folder ``<name>-<key>.partial-<host>-<pid>-<ns>``
and renamed into place when it has finished; inside it
``complete.json`` (written last, by a temporary name and a rename) marks a run whose results are
good. So a kill -9 at any instant leaves either a ``.partial-`` folder (never mistaken for a
result) or a finished folder, and a folder without the marker is a finished run that failed.

The store deletes only what it made: a store folder is created by the harness, or is empty, or
already carries the store's marker (an existing non-empty folder without it is refused), and
:meth:`RunStore.prune` removes only entries of the store's own shape (an engine folder, a
key-shaped name, the run's ``identity.json`` naming that key). ``complete.json`` lists the SHA-256
of every file of the run; a run whose files do not match is not complete, so it is rerun.

The key is 20 hex digits of SHA-256 over the run's identity (:class:`RunIdentity`): the canonical
scenario, the stage, the engine and its version, the adapter version, the variant and the keys of
the runs it starts from (``upstream``), so a change anywhere upstream changes every key below it
and nothing else.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

MARKER = "demxval-store.json"
FORMAT = 1
COMPLETE = "complete.json"
#: a complete run's marker once it failed to read back (it is then rerun)
UNREADABLE = "unreadable.json"
RECORD = "record.json"
IDENTITY = "identity.json"
PROVENANCE = "provenance.json"
HARNESS_LOG = "harness.log"
PARTIAL = ".partial-"
STALE = ".stale-"
KEY_DIGITS = 20
#: a partial folder of another host (or of no live process here) untouched this long is abandoned
ABANDONED_AFTER = 600.0
#: the name of a run folder the store made: <scenario name>-<key>, maybe .partial-<host>-<pid>-<ns> or .stale-<pid>-<ns>
ENTRY = re.compile(rf"[A-Za-z0-9_][A-Za-z0-9_.-]{{0,59}}-(?P<key>[0-9a-f]{{{KEY_DIGITS}}})"
                   rf"(?:{re.escape(PARTIAL)}[A-Za-z0-9_.-]{{1,200}}|{re.escape(STALE)}[0-9]+-[0-9]+)?")


class StoreError(RuntimeError):
    """The store cannot be used (not writable, not a store, ambiguous key...)."""


@dataclass(frozen=True)
class RunIdentity:
    """Everything that decides a run's numbers: its key is a hash of exactly this.

    Attributes
    ----------
    scenario_json : str
        The scene's canonical JSON (:meth:`Scenario.canonical_json`).
    engine, engine_version, adapter_version : str
        Which engine, which build of it, which translation.
    variant : str or None
        An adapter variant (None: the harness's own mapping).
    stage : str
        The protocol stage ("run" for a single scene; e.g. "packing", "sweep" in chains).
    upstream : tuple of str
        Keys of the runs this one starts from (a sweep names its packing's key).
    """

    scenario_json: str
    engine: str
    engine_version: str
    adapter_version: str
    variant: str | None = None
    stage: str = "run"
    upstream: tuple[str, ...] = ()
    #: the scenario's name, if the caller knows it (else read from ``scenario_json``); not identity
    scene_name: str = field(default="", compare=False)

    def _head(self) -> dict:
        return {"stage": self.stage, "engine": self.engine, "engine_version": self.engine_version,
                "adapter_version": self.adapter_version, "variant": self.variant, "upstream": list(self.upstream)}

    def to_json(self) -> dict:
        """The identity as plain JSON (the scenario as an object, not a string)."""
        return {"scenario": json.loads(self.scenario_json), **self._head()}

    def _with_scenario(self, head: dict, **dump) -> str:
        """``json.dumps({**head, "scenario": <scenario_json as an object>}, **dump)`` without parsing the
        scene: its canonical JSON is spliced in where its placeholder lands (so a 900-bead scene costs
        no parse and no re-encoding, 30 ms each)."""
        text = json.dumps({**head, "scenario": _SCENE_SLOT}, **dump)
        return text.replace(json.dumps(_SCENE_SLOT), self.scenario_json, 1)

    @cached_property
    def key(self) -> str:
        """20 hex digits of SHA-256 over the sorted-key compact JSON of :meth:`to_json`.

        ``scenario_json`` is the scene's canonical JSON (sorted keys, compact), so splicing it in
        gives the bytes ``json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))`` would.
        """
        blob = self._with_scenario(self._head(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:KEY_DIGITS]

    def json_text(self) -> str:
        """The identity file's text: the key, the identity fields and the scenario (as an object)."""
        return self._with_scenario({"key": self.key, **self._head()}, indent=1, sort_keys=True) + "\n"

    @property
    def name(self) -> str:
        """The scenario's name, made safe for a folder name."""
        raw = self.scene_name or json.loads(self.scenario_json).get("meta", {}).get("name", "run")
        return re.sub(r"[^A-Za-z0-9_.-]", "_", raw)[:60] or "run"


#: where the scenario goes in :meth:`RunIdentity._with_scenario` (a string no scene JSON holds)
_SCENE_SLOT = "\u0000demxval-scenario\u0000"


@dataclass
class StoredRun:
    """One folder of the store, as found on disk."""

    path: Path
    key: str
    engine: str
    name: str
    state: str  # complete | corrupt | failed | interrupted | running
    status: str = ""
    finished: float | None = None
    identity: dict = field(default_factory=dict)
    record: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    @property
    def age(self) -> float:
        """Seconds since the run finished (or its folder was last touched)."""
        return time.time() - (self.finished if self.finished is not None else _newest_mtime(self.path))


def read_json(path: Path) -> dict:
    """A JSON file's object, or {} if it is missing or garbled."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON by a temporary name, then rename: a reader sees the old file or the whole new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{time.time_ns()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    os.replace(tmp, path)


class RunStore:
    """A folder of runs keyed by content.

    Parameters
    ----------
    root : path
        The store folder; created (with its marker file) by :meth:`ensure_writable`.
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"RunStore({str(self.root)!r})"

    # ------------------------------------------------------------------ checks
    def ensure_writable(self) -> None:
        """Create the store if needed and prove it writable; :class:`StoreError` if not.

        A new or empty folder becomes a store (its marker is written first); an existing folder
        without the marker that holds anything is refused, so that no command of the store ever
        works in a folder it did not make (``--store ~`` or ``--store .`` in a checkout).
        """
        self._refuse_foreign()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".write-test-{os.getpid()}-{time.time_ns()}"
            probe.write_text("ok")
            probe.unlink()
            if not (self.root / MARKER).exists():
                write_json_atomic(self.root / MARKER, {"format": FORMAT, "created": time.time()})
        except OSError as exc:
            raise StoreError(f"run store {str(self.root)!r} is not a writable folder: "
                             f"{exc.strerror or exc} (choose another with --store)") from None
        fmt = read_json(self.root / MARKER).get("format")
        if fmt != FORMAT:
            raise StoreError(f"{self.root / MARKER} says format {fmt!r}; this demxval writes format {FORMAT}")

    def _refuse_foreign(self) -> None:
        if (self.root / MARKER).is_file() or not os.path.lexists(self.root):
            return
        if not self.root.is_dir():
            raise StoreError(f"run store {str(self.root)!r} exists and is not a folder (choose another with --store)")
        try:
            empty = next(os.scandir(self.root), None) is None
        except OSError as exc:
            raise StoreError(f"run store {str(self.root)!r} cannot be read: {exc.strerror or exc}") from None
        if not empty:
            raise StoreError(f"{str(self.root)!r} is not a demxval run store (no {MARKER}) and is not empty: "
                             "give a new or empty folder to --store, or an existing store")

    def ensure_store(self) -> None:
        """:class:`StoreError` unless ``root`` is an existing store (before listing or pruning)."""
        if not (self.root / MARKER).is_file():
            raise StoreError(f"{str(self.root)!r} is not a demxval run store (no {MARKER}); "
                             "give the folder passed to --store")

    # ------------------------------------------------------------------ lookup
    def folder(self, ident: RunIdentity) -> Path:
        """Where the finished run of ``ident`` lives."""
        return self.root / ident.engine / f"{ident.name}-{ident.key}"

    @staticmethod
    def is_complete(folder: Path, key: str | None = None) -> bool:
        """True when ``folder`` holds a finished good run (of ``key``, if given) whose files all
        match the checksums of its ``complete.json`` (:func:`verify`)."""
        marker = read_json(Path(folder) / COMPLETE)
        return bool(marker) and (key is None or marker.get("key") == key) and verify(Path(folder), marker) is None

    def find(self, key: str) -> Path:
        """The finished folder whose key is or starts with ``key``; :class:`StoreError` if none or many."""
        if not re.fullmatch(r"[0-9a-f]{4,20}", key):
            raise StoreError(f"{key!r} is not a run key (4 to 20 hex digits, as `demxval runs list` shows)")
        hits = [p for p in self._folders() if PARTIAL not in p.name and STALE not in p.name
                and p.name.rsplit("-", 1)[-1].startswith(key)]
        if not hits:
            raise StoreError(f"no run {key} in {self.root}")
        if len(hits) > 1:
            raise StoreError(f"key prefix {key} is ambiguous: {', '.join(sorted(p.name for p in hits))}")
        return hits[0]

    def partials(self, ident: RunIdentity) -> list[Path]:
        """Unfinished attempts at ``ident`` (for progress readers)."""
        final = self.folder(ident)
        return sorted(final.parent.glob(final.name + PARTIAL + "*"))

    # ------------------------------------------------------------------ writing
    def begin(self, ident: RunIdentity) -> Path:
        """A fresh, empty partial folder for an attempt at ``ident``."""
        final = self.folder(ident)
        final.parent.mkdir(parents=True, exist_ok=True)
        partial = final.with_name(f"{final.name}{PARTIAL}{socket.gethostname()}-{os.getpid()}-{time.time_ns()}")
        partial.mkdir()
        (partial / IDENTITY).write_text(ident.json_text())  # a fresh folder: nobody reads it half-written
        return partial

    def commit(self, ident: RunIdentity, partial: Path, ok: bool) -> Path:
        """Mark ``partial`` complete (if ``ok``) and rename it into place; returns the final folder.

        If another process finished the same key first, its folder is kept and ours dropped
        (the same key gives the same numbers). An earlier failed attempt is moved aside first,
        so at every instant the final name holds a whole run or nothing.
        """
        final = self.folder(ident)
        if ok:
            write_json_atomic(partial / COMPLETE, {"key": ident.key, "finished": time.time(),
                                                   "checksums": checksums(partial)})
        if self.is_complete(final, ident.key):
            shutil.rmtree(partial, ignore_errors=True)
            return final
        stale = None
        if final.exists():
            stale = final.with_name(f"{final.name}{STALE}{os.getpid()}-{time.time_ns()}")
            final.rename(stale)
        try:
            partial.rename(final)
        except OSError:
            if not self.is_complete(final, ident.key):
                raise
            shutil.rmtree(partial, ignore_errors=True)  # a concurrent commit of the same key won
        if stale is not None:
            shutil.rmtree(stale, ignore_errors=True)
        return final

    def mark_unreadable(self, folder: Path, message: str) -> None:
        """A complete run that could not be read back: its marker is set aside (``unreadable.json``,
        with why), so it is listed as failed, pruned with --incomplete and rerun, never reused as ok."""
        folder = Path(folder)
        marker = read_json(folder / COMPLETE)
        if not marker or not _own(folder):
            return
        write_json_atomic(folder / UNREADABLE, {**marker, "unreadable": message, "when": time.time()})
        try:
            os.unlink(folder / COMPLETE)
        except FileNotFoundError:
            pass

    # ------------------------------------------------------------------ listing
    def entries(self) -> list[StoredRun]:
        """Every run folder the store made (finished or not), oldest first."""
        runs = [self._entry(p) for p in self._folders() if _own(p)]
        return sorted(runs, key=lambda r: (r.finished or _newest_mtime(r.path), r.path.name))

    def _folders(self) -> list[Path]:
        """``<root>/<engine>/<entry>`` folders of entry-shaped names (no links, no dot-folders)."""
        from .adapters import ENGINES

        out = []
        for engine in ENGINES:
            top = self.root / engine
            if top.is_symlink() or not top.is_dir():
                continue
            out += [p for p in top.iterdir() if ENTRY.fullmatch(p.name) and not p.is_symlink() and p.is_dir()]
        return out

    def _entry(self, path: Path) -> StoredRun:
        base = path.name.split(PARTIAL)[0].split(STALE)[0]
        name, _, key = base.rpartition("-")
        ident, record = read_json(path / IDENTITY), read_json(path / RECORD)
        marker = read_json(path / COMPLETE)
        if PARTIAL in path.name:
            state = "running" if _live(path.name.split(PARTIAL)[1], path) else "interrupted"
        elif STALE in path.name:
            state = "interrupted"
        elif marker.get("key") == key:
            state = "complete" if verify(path, marker) is None else "corrupt"
        else:
            state = "failed" if record else "interrupted"
        return StoredRun(path, key, path.parent.name, name, state, record.get("status", ""),
                         marker.get("finished"), ident, record, read_json(path / PROVENANCE))

    def show(self, key: str) -> StoredRun:
        """The stored run of ``key`` (a unique prefix will do)."""
        return self._entry(self.find(key))

    def prune(self, *, incomplete: bool = False, older_than: float | None = None,
              dry_run: bool = False) -> list[StoredRun]:
        """Delete runs: unfinished or failed ones (``incomplete``), those older than ``older_than`` s.

        Both given: runs that are both. Runs of a live process are never deleted. Returns what
        was (or, with ``dry_run``, would be) deleted.
        """
        if not incomplete and older_than is None:
            raise StoreError("prune needs --incomplete, --older-than and/or --derived (nothing is pruned by default)")
        self.ensure_store()
        doomed = [r for r in self.entries() if r.state != "running"
                  and (not incomplete or r.state != "complete")
                  and (older_than is None or r.age > older_than)]
        if not dry_run:
            for r in doomed:
                _remove(r.path)
        return doomed


def _own(path: Path) -> bool:
    """Did the store make this folder? Its name is entry-shaped and its identity.json names that key
    (an attempt killed before writing it is an empty folder: also its own)."""
    m = ENTRY.fullmatch(path.name)
    if m is None or path.is_symlink():
        return False
    if read_json(path / IDENTITY).get("key") == m.group("key"):
        return True
    return PARTIAL in path.name and next(os.scandir(path), None) is None


def _remove(path: Path) -> None:
    """Delete a run folder of the store, re-checked just before (never a link, never a foreign folder)."""
    if not _own(path):
        return
    if next(os.scandir(path), None) is None:
        os.rmdir(path)
    else:
        shutil.rmtree(path, ignore_errors=True)


def checksums(folder: Path) -> dict[str, str]:
    """SHA-256 of every regular file under ``folder`` (relative POSIX path -> hex), complete.json aside."""
    out = {}
    for dirpath, _dirs, files in os.walk(folder):
        for name in files:
            p = Path(dirpath) / name
            rel = p.relative_to(folder).as_posix()
            if rel != COMPLETE and p.is_file() and not p.is_symlink():
                out[rel] = _sha256(p)
    return dict(sorted(out.items()))


def verify(folder: Path, marker: dict) -> str | None:
    """None if the files of ``folder`` are exactly those of ``marker["checksums"]``; else what differs."""
    want = marker.get("checksums")
    if not isinstance(want, dict):
        return "complete.json holds no checksums (a run stored before they were kept)"
    try:
        have = checksums(folder)
    except OSError as exc:
        return f"cannot read the run's files: {exc.strerror or exc}"
    for rel in sorted(set(want) | set(have)):
        if want.get(rel) != have.get(rel):
            what = "missing" if rel not in have else ("not listed" if rel not in want else "changed")
            return f"{rel} is {what} since the run was stored"
    return None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _live(tag: str, path: Path) -> bool:
    """Is the partial folder tagged ``<host>-<pid>-<ns>`` still being written?"""
    host, _, rest = tag.rpartition("-")  # rest = ns
    host, _, pid = host.rpartition("-")
    if host == socket.gethostname() and pid.isdigit():
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    return time.time() - _newest_mtime(path) < ABANDONED_AFTER


def _newest_mtime(path: Path) -> float:
    """Latest modification time of a folder or any file directly in it."""
    times = [path.stat().st_mtime] if path.exists() else [0.0]
    try:
        times += [p.stat().st_mtime for p in path.iterdir()]
    except OSError:
        pass
    return max(times)


def parse_age(text: str) -> float:
    """Seconds in ``"90"``, ``"90s"``, ``"30m"``, ``"12h"``, ``"7d"``; ValueError otherwise."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([smhd]?)\s*", str(text))
    if not m:
        raise ValueError(f"{text!r} is not an age: use e.g. 90s, 30m, 12h or 7d")
    return float(m.group(1)) * {"": 1, "s": 1, "m": 60, "h": 3600, "d": 86400}[m.group(2)]
