"""Reading scenario files (TOML) into validated :class:`Scenario` objects with readable errors.

A scenario file is untrusted input: it is read bounded (:mod:`.files`), and every failure of
loading (the file, the TOML, generation, packing files, validation) is a :class:`ScenarioError`
whose lines name the field; nothing else escapes (tests/test_fuzz_scenarios.py checks it).
"""

from __future__ import annotations

import glob
import os
import tomllib
from functools import lru_cache
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from .errors import FieldErrors, ScenarioError, format_validation_error
from .files import MAX_SCENARIO_BYTES, inside, read_bounded
from .generate import resolve
from .model import Scenario
from .show import shown

__all__ = ["ScenarioError", "scenario_from_dict", "scenario_from_text", "load_scenario", "locate",
           "library_names", "library_path", "format_validation_error"]

#: the first line of an error that is a bug of the harness, not of the scenario (the fuzz test looks for it)
INTERNAL = "internal error"


def scenario_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> Scenario:
    """Validate a plain dict (as read from TOML or canonical JSON).

    ``particle_sets`` and ``packing`` are resolved into explicit particles first
    (:func:`generate.resolve`); ``base_dir`` is the folder packing files are named in (default:
    the working folder). Raises :class:`ScenarioError` and nothing else.
    """
    if not isinstance(data, dict):
        raise ScenarioError(source, [f"(scenario) = {shown(data)}: a scenario is a table of sections"])
    if "family" in data:
        raise ScenarioError(source, ["family: this file is a family of scenes; read it with load_scenarios() "
                                     "(demxval run and demxval validate do)"])
    try:
        data = resolve(data, base_dir)
        return Scenario.model_validate(data)
    except FieldErrors as err:
        raise ScenarioError(source, err.problems) from None
    except ValidationError as err:
        raise ScenarioError(source, format_validation_error(err)) from None
    except RecursionError:
        raise ScenarioError(source, ["(scenario): nested too deeply"]) from None
    except Exception as exc:  # noqa: BLE001 - a harness bug must still not escape as a traceback
        raise ScenarioError(source, [f"(scenario): {INTERNAL} ({type(exc).__name__}: {shown(str(exc), 120)}); "
                                     "please report it with the scenario"]) from None


def scenario_from_text(text: str, source: str = "<text>", base_dir=None) -> Scenario:
    """Parse TOML text and validate it (:func:`scenario_from_dict`); :class:`ScenarioError` only."""
    return scenario_from_dict(_toml(text, source), source, base_dir)


def _toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(source, [f"not valid TOML: {shown(str(err), 200)[1:-1]}"]) from None
    except RecursionError:
        raise ScenarioError(source, ["not valid TOML: nested too deeply"]) from None


def _is_bare(name: object) -> bool:
    """A library name rather than a path: a string without a folder or a suffix."""
    return isinstance(name, str) and "/" not in name and Path(name).suffix == "" and name not in ("", ".", "..")


def locate(arg: str) -> tuple[str | Path, str | None]:
    """What a command-line argument names, and a note when a bare name is a file of the working folder.

    A bare name (no folder, no suffix) that exists in the working folder is that file (as any path
    on a command line is), and the note says so; otherwise a bare name is a library scene.
    """
    if _is_bare(arg) and os.path.lexists(arg):
        also = f" (not the library scene {arg!r})" if arg in library_names() else ""
        return Path.cwd() / arg, f"note: {shown(arg)} is the file ./{shown(arg)[1:-1]} of the working folder{also}"
    return arg, None


def scenario_files(inputs: list[str]) -> list[Path | str]:
    """The scenario files named by ``inputs``: files, folders (their ``*.toml``, sorted), globs, or
    library names; ``ScenarioError`` for one that names nothing. What ``demxval run`` and ``demxval validate``
    take."""
    out: list[Path | str] = []
    missing = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(p.glob("*.toml")) or ([item] if item in library_names() else [])
        elif p.is_file():
            found = [p]
        elif any(c in item for c in "*?["):
            found = sorted(Path(f) for f in glob.glob(item, recursive=True) if Path(f).is_file())
        elif item in library_names():
            found = [item]
        else:
            found = []
        if not found:
            missing.append(f"{item}: no such file, folder with *.toml files, matching glob, or library scene")
        out += found
    if missing:
        raise ScenarioError("demxval run", missing)
    return list(dict.fromkeys(out))


def read_scenario_text(path: Path) -> str:
    """The text of a scenario file, read bounded (:func:`.files.read_bounded`); :class:`ScenarioError`
    for a missing, unreadable or oversized file."""
    try:
        return read_bounded(path, MAX_SCENARIO_BYTES, "scenario file")
    except ValueError as err:
        hint = f"; library scenarios: {', '.join(library_names())}" if str(err).startswith("no such file") else ""
        raise ScenarioError(str(path), [f"{err}{hint}"]) from None


def read_scenario_tables(path: Path) -> dict:
    """The TOML tables of a scenario file, read bounded; :class:`ScenarioError` for a missing file or bad TOML."""
    return _toml(read_scenario_text(path), str(path))


def library_target(path: str | Path) -> Path:
    """The file a scenario argument names: a library scene for a bare library name (never a file
    of the working folder, see :func:`locate`), else the path itself."""
    return library_path(path) if _is_bare(path) and path in library_names() else Path(path)


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario file, or a library scene by its bare name (never a file of the working folder).

    Raises :class:`ScenarioError` (and nothing else) for every problem of the file or its content.
    """
    path = library_target(path)
    text = read_scenario_text(path)
    data = _toml(text, str(path))
    return _load_cached(text, str(path), str(path.parent), _packing_stamp(data, path.parent))


def _packing_stamp(data: dict, base_dir: Path):
    """(path, mtime, size) of the packing file a scenario names, for the cache key (None if unusable)."""
    pk = data.get("packing")
    if not isinstance(pk, dict) or "file" not in pk:
        return None
    try:
        st = inside(base_dir, pk["file"], "packing.file").stat()
    except (OSError, ValueError):
        return None
    return pk["file"], st.st_mtime_ns, st.st_size, st.st_ino


@lru_cache(maxsize=64)
def _load_cached(text: str, source: str, base_dir: str, packing_stamp) -> Scenario:
    """Scenarios are immutable, so the same file text (and packing file) gives the same object;
    this spares regenerating large particle sets (4100 beads: seconds) on every load."""
    del packing_stamp  # part of the cache key only
    return scenario_from_text(text, source, base_dir)


def library_names() -> list[str]:
    """Names of the scenarios shipped in ``scenarios/library``."""
    return list(_library_names())


@lru_cache(maxsize=1)
def _library_names() -> tuple[str, ...]:
    lib = resources.files("demxval.scenarios") / "library"
    return tuple(sorted(p.name.removesuffix(".toml") for p in lib.iterdir() if p.name.endswith(".toml")))


def library_path(name: str) -> Path:
    """Path of a library scenario by name."""
    return Path(str(resources.files("demxval.scenarios") / "library" / f"{name}.toml"))
