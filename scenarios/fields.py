"""Field paths into a scenario (``contact.damping.restitution``, ``particles[*].radius``): parse, set, unit.

A path is dot-separated names, each optionally followed by list indices ``[i]`` or ``[*]`` (every
item): ``materials[0].youngs_modulus``, ``particles[1].velocity[0]``, ``particles[*].radius``.
Paths address the scenario file's tables (before validation) and the validated model alike.
"""

from __future__ import annotations

import re
import types
import typing
from typing import Any, Union

from pydantic import BaseModel

from .show import shown
from .units import ToSI

_SEGMENT = re.compile(r"([a-z_][a-z0-9_]*)((?:\[(?:\d+|\*)\])*)")
_INDEX = re.compile(r"\[(\d+|\*)\]")
#: longest path accepted
MAX_PATH = 200


def parse_path(path: str) -> list[str | int]:
    """The steps of a path: names (str), indices (int) and ``"*"``; ``ValueError`` saying what is wrong."""
    if not isinstance(path, str) or not path or len(path) > MAX_PATH:
        raise ValueError(f"a field path is a string like 'contact.damping.restitution' (got {shown(path)})")
    steps: list[str | int] = []
    for part in path.split("."):
        m = _SEGMENT.fullmatch(part)
        if m is None:
            raise ValueError(f"{shown(path)}: {shown(part)} is not a field name with optional [index] or [*]")
        steps.append(m.group(1))
        steps += [int(i) if i != "*" else "*" for i in _INDEX.findall(m.group(2))]
    return steps


def _show(steps: list) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) or s == "*" else ("." if out else "") + s
    return out


def set_path(data: dict, path: str, value: Any) -> None:
    """Set the field at ``path`` of a scenario file's tables (in place); missing tables are created.

    Raises
    ------
    ValueError
        For an index beyond a list, or a step into something that is not a table or a list.
    """
    steps = parse_path(path)
    _set(data, steps, value, [])


def _set(node: Any, steps: list, value: Any, done: list) -> None:
    step, rest = steps[0], steps[1:]
    where = _show(done + [step])
    if isinstance(step, str) and step != "*":
        if not isinstance(node, dict):
            raise ValueError(f"{where}: {_show(done) or 'the scenario'} is not a table")
        if not rest:
            node[step] = value
            return
        if step not in node:
            node[step] = {} if isinstance(rest[0], str) and rest[0] != "*" else None
        if node[step] is None:
            raise ValueError(f"{where}: no such list in the file")
        _set(node[step], rest, value, done + [step])
        return
    if not isinstance(node, list):
        raise ValueError(f"{where}: {_show(done)} is not a list")
    targets = range(len(node)) if step == "*" else [step]
    for i in targets:
        if i >= len(node):
            raise ValueError(f"{where}: the file has {len(node)} item(s) in {_show(done)}")
        if rest:
            _set(node[i], rest, value, done + [i])
        else:
            node[i] = value


def _unwrap(tp: Any) -> Any:
    """The model or item type inside Optional / tuple / Annotated."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _unwrap(args[0]) if len(args) == 1 else tp
    return tp


def _converter(metadata) -> ToSI | None:
    for m in metadata:
        func = getattr(m, "func", None)
        if isinstance(func, ToSI):
            return func
    return None


def _find_converter(tp: Any) -> ToSI | None:
    """The unit conversion attached to a type (inside Annotated and Optional)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        args = typing.get_args(tp)
        return _converter(args[1:]) or _find_converter(args[0])
    if origin in (Union, types.UnionType):
        return next((c for c in map(_find_converter, typing.get_args(tp)) if c is not None), None)
    return None


def _item_type(tp: Any) -> Any:
    """The item type of a (possibly Optional / Annotated) tuple or list type."""
    args = typing.get_args(_unwrap(tp))
    return args[0] if args else None


def field_converter(model: type[BaseModel], path: str) -> ToSI | None:
    """The unit conversion of the field at ``path`` of ``model`` (None: a plain number, or no such field)."""
    tp: Any = model
    metadata: list = []
    for step in parse_path(path):
        if isinstance(step, int) or step == "*":
            tp, metadata = _item_type(tp), []
            continue
        base = _unwrap(tp)
        if not (isinstance(base, type) and issubclass(base, BaseModel)) or step not in base.model_fields:
            return None
        info = base.model_fields[step]
        tp, metadata = info.annotation, list(info.metadata)
    return _converter(metadata) or _find_converter(tp)


def field_unit(model: type[BaseModel], path: str) -> str:
    """The SI unit of the field at ``path`` ('' for a plain number)."""
    conv = field_converter(model, path)
    return conv.unit if conv is not None else ""
