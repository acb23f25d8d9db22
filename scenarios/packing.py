"""The neutral packing file: one engine's end-of-stage state, readable as any engine's start.

JSON (numbers written with Python's shortest round-trip repr, so a position read back is the
same double that was written)::

    {"format": "demxval-packing/1",
     "scenario": hash, "scenario_name": ..., "engine": ..., "engine_version": ..., "stage": ...,
     "step": int, "time": s,
     "box": {"lo": [3], "hi": [3], "periodic": [3]},
     "walls": [{"name": ..., "point": [3], "normal": [3], "stress": Pa or null}],
     "particles": {"material": [N], "radius": [N], "position": [N x 3],
                   "velocity": [N x 3], "angular_velocity": [N x 3]},
     "contacts": {"i": [C], "j": [C], "fn": [C], "ft": [C]}}      (optional)

``contacts`` (optional: only in the end packing of a stage that asks for it, ``contacts = true``,
and only from an engine that can write it; absent from every other file, old ones included): one
entry per contact the engine had at the stage's last step. ``i`` is a particle's 0-based index;
``j`` the other particle's (``j > i``), or ``-1 - k`` for a contact with wall ``k`` (the index in
``walls``, which is the scene's wall order); ``fn`` the magnitude of the normal contact force |Fn|
[N] and ``ft`` that of the tangential force vector |Ft| [N] (both as the engine reports them: the
elastic and damping parts together). The packing keeps no contact history: a scene loading this
file starts without tangential springs whatever the table holds; the table is for measuring
(``metrics.packing.near_cone_fraction``).

A scenario loads one with ``[packing] file = "..."`` (relative to the scenario file), optionally
``velocities = "zero"``; its domain must be the packing's box.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .files import MAX_PACKING_BYTES, inside, read_bounded
from .limits import MAX_ITEMS, MAX_PARTICLES
from .show import shown
from .units import length_si, si_domain

FORMAT = "demxval-packing/1"


@dataclass(frozen=True)
class Contacts:
    """A packing's contact table (module docstring): per contact ``i``, ``j`` (``-1 - k``: wall ``k``),
    ``fn`` = |Fn| [N] and ``ft`` = |Ft| [N], arrays of one length."""

    i: np.ndarray
    j: np.ndarray
    fn: np.ndarray
    ft: np.ndarray

    def __len__(self) -> int:
        return len(self.i)

    @property
    def wall(self) -> np.ndarray:
        """True where the contact is with a wall (``j < 0``)."""
        return self.j < 0

    def to_json(self) -> dict:
        """The file's ``contacts`` object."""
        return {"i": self.i.tolist(), "j": self.j.tolist(), "fn": self.fn.tolist(), "ft": self.ft.tolist()}


@dataclass
class Packing:
    """A packing in memory (SI units)."""

    box_lo: np.ndarray
    box_hi: np.ndarray
    periodic: tuple[bool, bool, bool]
    material: list[str]
    radius: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    walls: list[dict] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    #: the contact table at the stage's end, where the scene asked for it and the engine wrote it
    contacts: Contacts | None = None

    def to_json(self) -> dict:
        """The file's JSON object (``contacts`` only when there is a table)."""
        d = {"format": FORMAT, **self.meta,
             "box": {"lo": self.box_lo.tolist(), "hi": self.box_hi.tolist(), "periodic": list(self.periodic)},
             "walls": self.walls,
             "particles": {"material": list(self.material), "radius": self.radius.tolist(),
                           "position": self.position.tolist(), "velocity": self.velocity.tolist(),
                           "angular_velocity": self.angular_velocity.tolist()}}
        if self.contacts is not None:
            d["contacts"] = self.contacts.to_json()
        return d


def write_packing(path: str | Path, packing: Packing) -> Path:
    """Write atomically (temporary name, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(packing.to_json()))
    tmp.replace(path)
    return path


def read_packing(path: str | Path, limit: int = MAX_PACKING_BYTES) -> Packing:
    """Read a packing file; ``ValueError`` naming what is wrong if it is not one.

    The file is read as untrusted input (:func:`files.read_bounded`: a regular file of at most
    ``limit`` bytes) and every part is checked: shapes, finite numbers, at most
    :data:`model.MAX_PARTICLES` particles.
    """
    path = Path(path)
    try:
        d = json.loads(read_bounded(path, limit, "packing file"))
    except RecursionError:
        raise ValueError(f"{path.name}: cannot read a packing file: nested too deeply") from None
    except ValueError as exc:
        raise ValueError(f"{path.name}: cannot read a packing file: {shown(str(exc), 200)[1:-1]}") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        fmt = d.get("format") if isinstance(d, dict) else None
        raise ValueError(f"{path.name}: format {shown(fmt)} is not {FORMAT!r}")
    try:
        return _packing(d)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        what = f"no {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ValueError(f"{path.name}: cannot read a packing file: {shown(what, 200)[1:-1]}") from None


def _floats(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (-1: any length); ``ValueError`` otherwise."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise ValueError(f"{what} is not a list of numbers")
    arr = np.array(value, dtype=float)
    if arr.ndim != len(shape) or any(n not in (-1, m) for n, m in zip(shape, arr.shape)):
        raise ValueError(f"{what} has shape {list(arr.shape)}, not {[n if n >= 0 else 'N' for n in shape]}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} holds a non-finite number")
    return arr


def _packing(d: dict) -> Packing:
    """A :class:`Packing` from a file's JSON object, every part checked (``ValueError``, ``KeyError``)."""

    p, box = d["particles"], d["box"]
    radius = _floats(p["radius"], (-1,), "particles.radius")
    n = len(radius)
    if n > MAX_PARTICLES:
        raise ValueError(f"{n} particles; at most {MAX_PARTICLES}")
    arr = {k: _floats(p[k], (n, 3), f"particles.{k}") for k in ("position", "velocity", "angular_velocity")}
    material = p["material"]
    if not isinstance(material, list) or len(material) != n or not all(isinstance(m, str) and len(m) <= 40
                                                                          for m in material):
        raise ValueError(f"particles.material is not a list of {n} names")
    periodic = box["periodic"]
    if not isinstance(periodic, list) or len(periodic) != 3 or not all(isinstance(b, bool) for b in periodic):
        raise ValueError("box.periodic is not 3 booleans")
    walls = d.get("walls", [])
    if not isinstance(walls, list) or len(walls) > MAX_ITEMS or not all(_wall_entry(w) for w in walls):
        raise ValueError("walls is not a list of {name, point, normal, stress} entries")
    meta = {k: v for k, v in d.items() if k not in ("format", "box", "walls", "particles", "contacts")}
    contacts = None if d.get("contacts") is None else check_contacts(contacts_from_json(d["contacts"]), n, len(walls))
    return Packing(_floats(box["lo"], (3,), "box.lo"), _floats(box["hi"], (3,), "box.hi"), tuple(periodic),
                   list(material), radius, arr["position"], arr["velocity"], arr["angular_velocity"], walls, meta,
                   contacts)


def contacts_from_json(c) -> Contacts:
    """A :class:`Contacts` from a file's ``contacts`` object (shapes and numbers checked, not the indices)."""
    if not isinstance(c, dict):
        raise ValueError("contacts is not a table of i, j, fn, ft")
    fn = _floats(c["fn"], (-1,), "contacts.fn")
    m = len(fn)
    ij = [_floats(c[k], (m,), f"contacts.{k}") for k in ("i", "j")]
    if any((a != np.round(a)).any() or (np.abs(a) > 2 * MAX_PARTICLES).any() for a in ij):
        raise ValueError("contacts.i and contacts.j hold a number that is not a particle or wall index")
    return Contacts(ij[0].astype(np.int64), ij[1].astype(np.int64), fn, _floats(c["ft"], (m,), "contacts.ft"))


def check_contacts(c: Contacts, n_particles: int, n_walls: int) -> Contacts:
    """``c`` if its indices fit ``n_particles`` and ``n_walls`` and its forces are magnitudes (>= 0);
    ``ValueError`` naming the first bad entry otherwise."""
    bad = ((c.i < 0) | (c.i >= n_particles) | (c.j >= n_particles) | (c.j < -n_walls)
           | ((c.j >= 0) & (c.j <= c.i)) | (c.fn < 0) | (c.ft < 0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"contacts[{k}] = (i {int(c.i[k])}, j {int(c.j[k])}, fn {float(c.fn[k])!r}, "
                         f"ft {float(c.ft[k])!r}): needs "
                         f"0 <= i < j < {n_particles} or j = -1 - wall index (of {n_walls} walls), fn, ft >= 0")
    return c


def _wall_entry(w) -> bool:
    """Is ``w`` a wall entry of a packing file: a name, a finite point (and normal) of 3 numbers?"""
    if not isinstance(w, dict) or not isinstance(w.get("name"), str) or len(w["name"]) > 40:
        return False
    _floats(w.get("point"), (3,), f"walls.{w['name']}.point")
    return True


def apply_packing(cfg: dict, data: dict, base_dir=None) -> tuple[list[dict], list[dict], dict]:
    """Particles and walls of a scenario dict taken from the packing named in ``cfg``.

    Returns the explicit particles, the walls moved to the packing's positions, and the source
    record. Raises ``ValueError`` (naming ``packing.file``) if the file is unreadable, or its box
    is not the scenario's domain.
    """
    if not isinstance(cfg, dict):
        raise ValueError(f"packing = {shown(cfg)}: a table with file (required) and velocities")
    unknown = set(cfg) - {"file", "velocities"}
    if unknown or "file" not in cfg:
        raise ValueError(f"packing: fields {shown(sorted(map(str, cfg)))}; allowed: file (required), velocities")
    velocities = cfg.get("velocities", "keep")
    if velocities not in ("keep", "zero"):
        raise ValueError(f"packing.velocities = {shown(velocities)}: allowed 'keep' or 'zero'")
    path = inside(base_dir, cfg["file"], "packing.file")
    try:
        pk = read_packing(path)
    except ValueError as exc:
        raise ValueError(f"packing.file = {shown(cfg['file'])}: {exc}") from None
    dom = si_domain(data)
    scale = float(np.max(np.abs(np.array(dom["hi"]) - np.array(dom["lo"]))))
    if (not np.allclose(pk.box_lo, dom["lo"], rtol=0, atol=1e-12 * scale)
            or not np.allclose(pk.box_hi, dom["hi"], rtol=0, atol=1e-12 * scale)
            or tuple(pk.periodic) != tuple(dom["periodic"])):
        raise ValueError(f"packing.file = {shown(cfg['file'])}: its box {pk.box_lo.tolist()} .. {pk.box_hi.tolist()} "
                         f"periodic {list(pk.periodic)} is not this scene's domain {dom['lo']} .. {dom['hi']} "
                         f"periodic {list(dom['periodic'])} (a packing from another scene?)")
    zero = velocities == "zero"
    particles = [{"position": pk.position[i].tolist(), "radius": float(pk.radius[i]), "material": pk.material[i],
                  "velocity": [0.0] * 3 if zero else pk.velocity[i].tolist(),
                  "angular_velocity": [0.0] * 3 if zero else pk.angular_velocity[i].tolist()}
                 for i in range(len(pk.radius))]
    moved = {w["name"]: w["point"] for w in pk.walls}
    walls = [dict(w, point=moved.get(w["name"], [length_si(c) for c in w["point"]])) for w in data.get("walls", ())]
    src = {"kind": "packing", "file": str(cfg["file"]), "velocities": velocities,
           **{k: _meta_value(pk.meta.get(k)) for k in ("scenario", "scenario_name", "engine", "engine_version",
                                                       "stage", "step")}}
    return particles, walls, src


def _meta_value(v):
    """A packing file's provenance value as kept in ``sources``: a short string or an int, else None."""
    if isinstance(v, str) and len(v) <= 80:
        return v
    return v if isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63 else None
