"""Derived results kept in the run store beside the runs: computed once per content key, read back after.

What a report computes from runs (a run's parsed output, a scene's theory reference, a run's
measurements, a figure's PNG) is a function of content: the run (its key), the physical scene,
the figure's data. Each is kept in ``<store>/.derived/<kind>/<key>.pickle``, where the key is 20
hex digits of SHA-256 over

- the kind and the caller's content key (the hash of what the value is a function of:
  :func:`content_key`), and
- the *code fingerprint* of what computes it (:func:`code_fingerprint`: every source file of the
  demxval packages involved, and the versions of the libraries, e.g. pandas for a pickled table).

So changing the code that computes a value, or a library it uses, changes its key: a stale value is
never read, and nothing is invalidated by hand. ``demxval runs prune --derived`` deletes them all
(they are rebuilt on demand). Files are written by a temporary name and a rename, so concurrent
writers of one key (same content, same value) and kill -9 leave a whole file or none. A file that
cannot be read back is recomputed. The files are pickles: a store is trusted like the code that
wrote it (never read a store from someone you would not take code from).

:func:`use` makes a store's derived values the current ones (``demxval report`` does, around a
study); without it :func:`current` keeps them in memory only, for the process.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
import json
import os
import pickle
import sys
import threading
import time
from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import pandas as pd

#: the folder of a store that holds derived values
DERIVED = ".derived"
KEY_DIGITS = 20
#: what each kind of value is computed by: the packages of its code fingerprint (demxval's own by
#: their source files, libraries by their versions; a pickle of pandas objects depends on pandas)
RESULTS_CODE = ("demxval.adapters", "demxval.scenarios", "numpy", "pandas")
REFERENCE_CODE = ("demxval.metrics", "demxval.scenarios", "numpy", "scipy", "pydantic")
MEASURE_CODE = ("demxval.metrics", "demxval.adapters", "demxval.scenarios", "numpy", "scipy", "pandas", "pydantic")
FIGURE_CODE = ("demxval.reports", "demxval.metrics", "demxval.scenarios", "numpy", "scipy", "pandas",
               "matplotlib", "pydantic")

_FINGERPRINTS: dict[tuple[str, ...], str] = {}
_MISSING = object()


# ----------------------------------------------------------------------------- keys
def code_fingerprint(packages: tuple[str, ...]) -> str:
    """SHA-256 (hex) over the source files (.py, .toml) of the ``demxval`` packages named in
    ``packages`` and the versions of the others (libraries).

    Computed once per process (the sources do not change under a running harness).
    """
    packages = tuple(sorted(packages))
    if packages not in _FINGERPRINTS:
        h = hashlib.sha256()
        for name in packages:
            if name.split(".")[0] != "demxval":
                h.update(f"{name}={_version(name)}\0".encode())
                continue
            root = Path(next(iter(import_module(name).__path__)))
            for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml") and p.is_file()):
                h.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(path.read_bytes())
        _FINGERPRINTS[packages] = h.hexdigest()
    return _FINGERPRINTS[packages]


def _version(library: str) -> str:
    """A library's version: its ``__version__`` if imported (a metadata lookup takes ~7 ms), else
    its distribution's, else "none"."""
    module = sys.modules.get(library)
    if getattr(module, "__version__", None):
        return str(module.__version__)
    try:
        return version(library)
    except PackageNotFoundError:
        return "none"


def content_key(*objects) -> str:
    """SHA-256 (hex) of the data of ``objects``: numbers, strings, arrays, DataFrames, dicts,
    sequences, dataclasses and plain objects (by their attributes), recursively.

    Equal data gives equal keys whatever the objects' identity; floats count bit for bit.
    """
    h = hashlib.sha256()
    for obj in objects:
        _feed(h, obj)
    return h.hexdigest()


def _feed(h, obj) -> None:
    """Add one object's data to the hash ``h`` (a type tag first, so ``1`` and ``"1"`` differ)."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, np.generic)):
        h.update(f"{type(obj).__name__}:{obj!r}\0".encode())
    elif isinstance(obj, np.ndarray):
        _feed_array(h, obj)
    elif isinstance(obj, (pd.DataFrame, pd.Series)):
        _feed_pandas(h, obj)
    elif isinstance(obj, dict):
        h.update(f"dict{len(obj)}\0".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
    elif isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        h.update(f"{type(obj).__name__}{len(items)}\0".encode())
        for x in items:
            _feed(h, x)
    elif callable(obj) and hasattr(obj, "__qualname__"):
        h.update(f"callable:{obj.__module__}.{obj.__qualname__}\0".encode())
    elif dataclasses.is_dataclass(obj):
        _feed(h, type(obj).__qualname__)
        _feed(h, {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})
    elif hasattr(obj, "model_dump_json"):  # a pydantic model (a Scenario): its canonical data
        _feed(h, type(obj).__qualname__)
        _feed(h, obj.model_dump_json())
    elif hasattr(obj, "__dict__"):
        _feed(h, type(obj).__qualname__)
        _feed(h, vars(obj))
    else:
        h.update(f"{type(obj).__qualname__}:{obj!r}\0".encode())


def _feed_array(h, a: np.ndarray) -> None:
    h.update(f"ndarray:{a.dtype.str}:{a.shape}\0".encode())
    if a.dtype.kind == "O":
        for x in a.ravel():
            _feed(h, x)
    else:
        h.update(np.ascontiguousarray(a).tobytes())


def _feed_pandas(h, obj) -> None:
    frame = obj.to_frame() if isinstance(obj, pd.Series) else obj
    h.update(f"{type(obj).__name__}:{frame.shape}\0".encode())
    _feed(h, [str(c) for c in frame.columns])
    _feed(h, [str(t) for t in frame.dtypes])
    _feed_array(h, pd.util.hash_pandas_object(frame, index=True).to_numpy())


# ----------------------------------------------------------------------------- the store
class Derived:
    """Derived values of one run store (or of this process only, ``root=None``).

    Parameters
    ----------
    root : path or None
        The run store's folder; values go to ``root/.derived/<kind>/``. None: memory only.
    memory : bool
        Also keep values in memory (repeated asks in this process cost nothing).
    """

    def __init__(self, root: str | os.PathLike | None, memory: bool = True):
        self.root = Path(root) / DERIVED if root is not None else None
        self.memory = {} if memory else None
        self._lock = threading.Lock()
        self.stats = {"memory": 0, "stored": 0, "computed": 0}

    def __repr__(self) -> str:
        return f"Derived({str(self.root) if self.root else None!r})"

    def key(self, kind: str, content: str, code: tuple[str, ...]) -> str:
        """The file key of a value of ``kind`` whose content key is ``content``."""
        blob = json.dumps([kind, content, code_fingerprint(code)]).encode()
        return hashlib.sha256(blob).hexdigest()[:KEY_DIGITS]

    def path(self, kind: str, key: str) -> Path | None:
        return self.root / kind / f"{key}.pickle" if self.root is not None else None

    def get(self, kind: str, content: str, compute, code: tuple[str, ...]):
        """The value of ``kind`` for ``content``: from memory, from the store, or ``compute()`` (then kept)."""
        key = self.key(kind, content, code)
        value = self.load(kind, key)
        if value is _MISSING:
            value = compute()
            self.stats["computed"] += 1
            self.save(kind, key, value)
        return value

    def load(self, kind: str, key: str):
        """A kept value, or the module's ``_MISSING`` marker."""
        if self.memory is not None and (kind, key) in self.memory:
            self.stats["memory"] += 1
            return self.memory[(kind, key)]
        path = self.path(kind, key)
        if path is None:
            return _MISSING
        try:
            with open(path, "rb") as f:
                value = pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError):
            return _MISSING  # absent, or written by code that no longer reads it: recompute
        self.stats["stored"] += 1
        self._remember(kind, key, value)
        return value

    def save(self, kind: str, key: str, value) -> None:
        """Keep a value (in memory, and in the store by a temporary name and a rename)."""
        self._remember(kind, key, value)
        path = self.path(kind, key)
        if path is None:
            return
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}-{time.time_ns()}")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except (OSError, pickle.PicklingError, AttributeError, TypeError):
            with contextlib.suppress(OSError):
                tmp.unlink()  # a value that does not pickle (or a store not writable): in memory only

    def _remember(self, kind: str, key: str, value) -> None:
        if self.memory is not None:
            with self._lock:
                self.memory[(kind, key)] = value


_CURRENT: contextvars.ContextVar[Derived | None] = contextvars.ContextVar("demxval_derived", default=None)
_PROCESS = Derived(None)


def current() -> Derived:
    """The derived values in use: those of the store given to :func:`use`, else this process's."""
    return _CURRENT.get() or _PROCESS


@contextlib.contextmanager
def use(store: str | os.PathLike):
    """Within the block, :func:`current` keeps derived values in ``store`` (a run store's folder)."""
    token = _CURRENT.set(Derived(Path(store)))
    try:
        yield _CURRENT.get()
    finally:
        _CURRENT.reset(token)


def of_run(outcome, kind: str, compute, *params, code: tuple[str, ...] = MEASURE_CODE):
    """A value computed from one stored run: ``compute()``, kept under the run's key and ``params``
    (what else the value depends on); computed every time for an outcome without a key (a run
    not in a store)."""
    if not getattr(outcome, "key", ""):
        return compute()
    return current().get(kind, content_key(outcome.key, params), compute, code)


def stored_results(root: str | os.PathLike, run_key: str):
    """The parsed results kept for the run ``run_key`` of the store ``root`` (None if none)."""
    d = Derived(root, memory=False)
    value = d.load("results", d.key("results", run_key, RESULTS_CODE))
    return None if value is _MISSING else value


def keep_results(root: str | os.PathLike, run_key: str, results) -> None:
    """Keep a good run's parsed results in the store ``root``, so it is parsed once."""
    d = Derived(root, memory=False)
    d.save("results", d.key("results", run_key, RESULTS_CODE), results)
