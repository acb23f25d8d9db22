"""Reading scenario files (TOML) into validated :class:`Scenario` objects with readable errors."""

from __future__ import annotations

import tomllib
from functools import lru_cache
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from .generate import resolve
from .model import Scenario


class ScenarioError(ValueError):
    """A scenario that cannot be used; ``problems`` lists one line per faulty field."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: invalid scenario\n" + "\n".join(f"  - {p}" for p in problems))


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("function-after", "function-before") or "[" in str(part):
            continue  # pydantic's internal validator names
        else:
            out += ("." if out else "") + str(part)
    return out or "(scenario)"


def format_validation_error(err: ValidationError) -> list[str]:
    """One line per error: ``field.path = value: what is wrong / allowed``."""
    lines = []
    errors = err.errors(include_url=False)
    deeper = [tuple(e["loc"]) for e in errors]
    for e in errors:
        loc_t = tuple(e["loc"])
        if e["type"] == "too_short" and any(d[: len(loc_t)] == loc_t and d != loc_t for d in deeper):
            continue  # pydantic repeats a failed item as "too short" on its list
        loc = _loc(tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            lines.append(f"{loc}: unknown field (value {e['input']!r}); check the spelling against docs/scenario-format.md")
        elif e["type"] in ("missing",):
            lines.append(f"{loc}: required field is missing")
        elif loc == "(scenario)" or e["type"] == "value_error" and msg.startswith(loc.split(".")[0]):
            lines.append(msg)
        elif isinstance(e["input"], dict):  # a whole section: its message says which field
            lines.append(f"{loc}: {msg}")
        else:
            lines.append(f"{loc} = {e['input']!r}: {msg}")
    return lines


def scenario_from_dict(data: dict, source: str = "<dict>", base_dir=None) -> Scenario:
    """Validate a plain dict (as read from TOML or canonical JSON).

    ``particle_sets`` and ``packing`` are resolved into explicit particles first
    (:func:`generate.resolve`); ``base_dir`` is where relative packing paths start.
    """
    if isinstance(data, dict) and "family" in data:
        raise ScenarioError(source, ["family: this file is a family of scenes; read it with load_scenarios() "
                                     "(demxval run and demxval validate do)"])
    try:
        data = resolve(data, base_dir)
    except ValueError as err:
        raise ScenarioError(source, [str(err)]) from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(source, format_validation_error(err)) from None


def read_scenario_tables(path: Path) -> dict:
    """The TOML tables of a scenario file; :class:`ScenarioError` for a missing file or bad TOML."""
    try:
        return tomllib.loads(path.read_text())
    except (FileNotFoundError, IsADirectoryError):
        raise ScenarioError(str(path), [f"no such file; library scenarios: {', '.join(library_names())}"]) from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(str(path), [f"not valid TOML: {err}"]) from None


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario file; a bare name (no suffix, no slash) is looked up in the library."""
    path = Path(path)
    if not path.exists() and path.suffix == "" and len(path.parts) == 1:
        path = library_path(path.name)
    data = read_scenario_tables(path)
    text = path.read_text()
    stamp = None
    if isinstance(data.get("packing"), dict) and "file" in data["packing"]:
        pk = Path(str(data["packing"]["file"]))
        pk = pk if pk.is_absolute() else path.parent / pk
        stamp = (str(pk), pk.stat().st_mtime_ns, pk.stat().st_size) if pk.exists() else None
    return _load_cached(text, str(path), str(path.parent), stamp)


@lru_cache(maxsize=64)
def _load_cached(text: str, source: str, base_dir: str, packing_stamp) -> Scenario:
    """Scenarios are immutable, so the same file text (and packing file) gives the same object;
    this spares regenerating large particle sets (4100 beads: seconds) on every load."""
    del packing_stamp  # part of the cache key only
    return scenario_from_dict(tomllib.loads(text), source, base_dir)


def library_names() -> list[str]:
    """Names of the scenarios shipped in ``scenarios/library``."""
    lib = resources.files("demxval.scenarios") / "library"
    return sorted(p.name.removesuffix(".toml") for p in lib.iterdir() if p.name.endswith(".toml"))


def library_path(name: str) -> Path:
    """Path of a library scenario by name."""
    return Path(str(resources.files("demxval.scenarios") / "library" / f"{name}.toml"))
