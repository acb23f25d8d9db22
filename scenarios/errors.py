"""The scenario's errors: :class:`ScenarioError` (one line per faulty field) and pydantic's, formatted.

Every value and key in a message is quoted and capped (:func:`show.shown`, :func:`show.key`), so
a scenario cannot forge a line of output (a key ``"x\\n::error file=x::"``) or flood it.
"""

from __future__ import annotations

import re

from pydantic import ValidationError

from .show import key, shown


#: a part of a pydantic location that names its own validators, not a field ("function-after[...]")
INTERNAL_LOC = re.compile(r"(?:function-(?:after|before|wrap|plain)|lax-or-strict|json-or-python|tagged-union|union|"
                          r"chain|default|nullable|constrained-\w+)(?:\[.*\])?", re.S)


class ScenarioError(ValueError):
    """A scenario that cannot be used; ``problems`` lists one line per faulty field."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = [p.replace("\n", "\\n") for p in problems]
        super().__init__(f"{shown(str(source), 200)[1:-1]}: invalid scenario\n"
                         + "\n".join(f"  - {p}" for p in self.problems))


class FieldErrors(ValueError):
    """Problems found while resolving a scenario dict (generation, packing files), before the model."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("; ".join(problems))


def field_path(loc: tuple, prefix: str = "") -> str:
    """``a.b[2]['odd key']`` from a pydantic location (its internal validator names skipped)."""
    out = prefix
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part == "[key]" or INTERNAL_LOC.fullmatch(str(part)) or str(part).startswith("probe:"):
            continue  # pydantic's internal validator names, the probe union's tags (model.AnyProbe)
        else:
            out += key(part) if out else key(part).removeprefix(".")
    return out or "(scenario)"


def format_validation_error(err: ValidationError, prefix: str = "") -> list[str]:
    """One line per error: ``field.path = value: what is wrong / allowed`` (``prefix``: the path above)."""
    lines = []
    errors = err.errors(include_url=False)
    deeper = [tuple(e["loc"]) for e in errors]
    for e in errors:
        loc_t = tuple(e["loc"])
        if e["type"] == "too_short" and any(d[: len(loc_t)] == loc_t and d != loc_t for d in deeper):
            continue  # pydantic repeats a failed item as "too short" on its list
        loc = field_path(loc_t, prefix)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            lines.append(f"{loc}: unknown field (value {shown(e['input'])}); check the spelling against "
                         "docs/scenario-format.md")
        elif e["type"] in ("missing",):
            lines.append(f"{loc}: required field is missing")
        elif not loc_t and (not prefix or msg.startswith(prefix)):
            lines.append(msg)  # a whole-scene check: its message starts with the field it is about
        elif not loc_t:
            lines.append(f"{prefix}.{msg}" if msg.split(" ")[0].isidentifier() else f"{prefix}: {msg}")
        elif e["type"] == "value_error" and msg.startswith(loc.split(".")[0]):
            lines.append(msg)
        elif isinstance(e["input"], dict):  # a whole section: its message says which field
            lines.append(f"{loc}: {msg}")
        else:
            lines.append(f"{loc} = {shown(e['input'])}: {_capped(msg)}")
    return lines


def _capped(msg: str, limit: int = 300) -> str:
    """A pydantic message cut to ``limit`` characters (they may quote the input)."""
    return msg if len(msg) <= limit else msg[:limit] + "..."
