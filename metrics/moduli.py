"""Elastic moduli of a packing from the wall records of a strain stage and a shear stage.

Constrained modulus (uniaxial strain). In a ``strain`` stage one wall moves along its normal by
a small strain while the opposite one stays fixed (the cell is periodic laterally, so lateral
strain is zero): ``M = d sigma_yy / d eps_yy``, with ``eps_yy = (h0 - h) / h0`` (``h`` the wall
gap, compression positive) and ``sigma_yy`` the mean of the two walls' normal stresses (the mean
cancels, to first order, the inertial stress difference across the column while the strain wave
travels).

Shear modulus (simple shear). In a ``shear`` stage one wall moves in its plane at
``tangential_velocity`` ``v_t``, the other fixed, the gap constant: ``G = d tau / d gamma`` with
``gamma = |v_t| (t - t0) / h`` and ``tau`` the tangential force the particles exert on the walls
along ``t = v_t / |v_t|`` over the cross-section, averaged over the two walls (the moving one is
held back, ``-F.t``; the fixed one is dragged along, ``+F.t``).

Each slope is a least-squares fit of the stage's record after the first ``skip`` fraction (the
first transit of the strain wave). Its uncertainty is the larger of the t-distribution 95 %
confidence half-width of the slope and half the difference between the slopes of the two halves
of the record: the residuals of a wall record are correlated (elastic waves ringing in the
column), which makes the regression's own interval too optimistic, and the half-to-half
difference also catches a stress-strain curve that is not straight (softening).

Isotropic moduli from ``M`` and ``G``: ``E = G (3 M - 4 G) / (M - G)``,
``nu = (M - 2 G) / (2 (M - G))``, uncertainties propagated to first order.

The paper's moduli (NOTES.md): ``E = 136 MPa, nu = 0.39`` at 55 kPa and ``E = 166 MPa,
nu = 0.40`` at 113 kPa. The text prints "1.36e8 kPa"; 1.36e8 Pa is the plausible reading
(**assumed**, see the seed NOTES), as only that matches the Hertzian ratio of the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..scenarios import Scenario
from .base import Measurement

#: the paper's moduli, confining stress [Pa] -> (E [Pa], nu); "kPa" read as Pa (NOTES.md, assumed)
PAPER_MODULI = {55e3: (1.36e8, 0.39), 113e3: (1.66e8, 0.40)}
#: the exponent effective medium theory predicts for modulus ~ sigma^n
EMT_EXPONENT = 1.0 / 3.0
CONFIDENCE = 0.95


@dataclass(frozen=True)
class LinearFit:
    """``y = slope x + intercept``: least squares with a t-distribution confidence interval."""

    slope: float
    intercept: float
    stderr: float
    half_width: float
    n: int
    r2: float
    confidence: float = CONFIDENCE

    @property
    def interval(self) -> tuple[float, float]:
        """Confidence interval of the slope."""
        return self.slope - self.half_width, self.slope + self.half_width


def linear_fit(x, y, confidence: float = CONFIDENCE) -> LinearFit:
    """Least-squares line (``scipy.stats.linregress``) and the t-interval of its slope.

    Raises
    ------
    ValueError
        With fewer than 3 points, or no spread in ``x``.
    """
    from scipy import stats  # here: importing scipy.stats takes 1 s, which a report of kept values skips

    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.ptp(x) == 0.0:
        raise ValueError(f"a slope with a confidence interval needs >= 3 points with distinct x; got {len(x)}")
    r = stats.linregress(x, y)
    t = stats.t.ppf(0.5 + confidence / 2.0, len(x) - 2)
    return LinearFit(float(r.slope), float(r.intercept), float(r.stderr), float(t * r.stderr), len(x),
                     float(r.rvalue**2), confidence)


# ============================================================================ stage records
def _stage_rows(scenario: Scenario, results, stage: str) -> pd.DataFrame:
    w = results.walls
    if w is None or w.empty or "stage" not in w.columns:
        raise ValueError(f"{results.engine}: no staged walls table (columns {list(getattr(w, 'columns', []))})")
    rows = w[w["stage"] == stage]
    if rows.empty:
        raise ValueError(f"{results.engine}: no wall rows for stage {stage!r}; stages: {sorted(set(w['stage']))}")
    names = {x.name for x in scenario.walls}
    return rows[rows["wall"].isin(names)].sort_values(["step", "wall"])


def _by_step(rows: pd.DataFrame, column: str) -> pd.DataFrame:
    """step x wall table of one column, only steps where every wall has a row."""
    return rows.pivot_table(index="step", columns="wall", values=column, aggfunc="last").dropna()


def _moving_wall(scenario: Scenario, stage: str, what: str):
    st = next((s for s in scenario.stages if s.name == stage), None)
    if st is None:
        raise ValueError(f"no stage {stage!r} in {scenario.meta.name!r}; stages: {[s.name for s in scenario.stages]}")
    for name, ctl in st.walls.items():
        m = ctl.motion
        if m is not None and (what == "normal" and m.velocity != 0.0 or what == "tangential" and any(m.tangential_velocity)):
            return scenario.wall(name), m
    raise ValueError(f"stage {stage!r} has no wall with a {what} motion")


@dataclass(frozen=True)
class StressStrain:
    """One stage's record: time [s], strain (eps or gamma), stress (sigma or tau) [Pa], and the fit."""

    kind: str
    time: np.ndarray
    strain: np.ndarray
    stress: np.ndarray
    fit: LinearFit
    halves: tuple[float, float]
    skip: float

    @property
    def modulus(self) -> float:
        return self.fit.slope

    @property
    def uncertainty(self) -> float:
        """max(confidence half-width, |slope(first half) - slope(second half)| / 2)."""
        return max(self.fit.half_width, abs(self.halves[0] - self.halves[1]) / 2.0)


def _fit_record(kind, t, strain, stress, skip) -> StressStrain:
    k0 = int(math.floor(skip * len(t)))
    x, y = strain[k0:], stress[k0:]
    fit = linear_fit(x, y)
    mid = len(x) // 2
    halves = tuple(linear_fit(a, b).slope if len(a) >= 3 else math.nan
                   for a, b in ((x[:mid + 1], y[:mid + 1]), (x[mid:], y[mid:])))
    return StressStrain(kind, t, strain, stress, fit, halves, skip)


def strain_record(scenario: Scenario, results, stage: str = "strain", skip: float = 0.1) -> StressStrain:
    """Axial strain and mean wall stress of a strain stage, and the fit giving ``M``."""
    rows = _stage_rows(scenario, results, stage)
    pos, walls = _by_step(rows, "position"), [scenario.wall(n) for n in sorted(set(rows["wall"]))]
    moving, _ = _moving_wall(scenario, stage, "normal")
    facing = [w for w in walls if w.axis == moving.axis]
    if len(facing) != 2:
        raise ValueError(f"stage {stage!r}: need two walls normal to {'xyz'[moving.axis]}, have {[w.name for w in facing]}")
    coord = {w.name: w.offset + w.sign * pos[w.name].to_numpy() for w in facing}
    lower, upper = sorted(facing, key=lambda w: -w.sign)
    gap = coord[upper.name] - coord[lower.name]
    strain = (gap[0] - gap) / gap[0]
    sigma = np.mean([_normal_stress(scenario, rows, w, pos.index) for w in facing], axis=0)
    t = _by_step(rows, "time").iloc[:, 0].to_numpy()
    return _fit_record("constrained", t, strain, sigma, skip)


def _wall_force(rows: pd.DataFrame, wall, steps) -> np.ndarray:
    """Force of the particles on ``wall`` at ``steps``, shape (len(steps), 3)."""
    return np.stack([_by_step(rows, c)[wall.name].reindex(steps).to_numpy() for c in ("fx", "fy", "fz")], axis=1)


def _normal_stress(scenario: Scenario, rows: pd.DataFrame, wall, steps) -> np.ndarray:
    return -(_wall_force(rows, wall, steps) @ np.array(wall.normal)) / scenario.cross_section(wall)


def shear_record(scenario: Scenario, results, stage: str = "shear", skip: float = 0.1) -> StressStrain:
    """Shear strain and wall shear stress of a shear stage, and the fit giving ``G``."""
    rows = _stage_rows(scenario, results, stage)
    moving, motion = _moving_wall(scenario, stage, "tangential")
    other = [w for w in scenario.walls if w.axis == moving.axis and w.name != moving.name]
    if len(other) != 1:
        raise ValueError(f"stage {stage!r}: need one wall facing {moving.name!r}")
    vt = np.array(motion.tangential_velocity, float)
    t_hat = vt / np.linalg.norm(vt)
    steps = _by_step(rows, "position").index
    force = {w.name: _wall_force(rows, w, steps) for w in (moving, other[0])}
    tau = (-(force[moving.name] @ t_hat) + force[other[0].name] @ t_hat) / (2.0 * scenario.cross_section(moving))
    pos = _by_step(rows, "position")
    gap = abs((moving.offset + moving.sign * pos[moving.name].to_numpy())
              - (other[0].offset + other[0].sign * pos[other[0].name].to_numpy()))
    t = _by_step(rows, "time").iloc[:, 0].to_numpy()
    t0 = _stage_start_time(scenario, results, stage, t[0])
    gamma = np.linalg.norm(vt) * (t - t0) / gap
    return _fit_record("shear", t, gamma, tau, skip)


def _stage_start_time(scenario: Scenario, results, stage: str, default: float) -> float:
    for st in results.meta.get("stages", ()):
        if st.get("name") == stage and st.get("start_step") is not None:
            return float(st["start_step"]) * scenario.dt
    return default


# ============================================================================ moduli
def constrained_modulus(scenario: Scenario, results, stage: str = "strain", skip: float = 0.1) -> Measurement:
    """``M = d sigma_yy / d eps_yy`` of a strain stage [Pa] (uncertainty: see module doc)."""
    r = strain_record(scenario, results, stage, skip)
    return Measurement("constrained_modulus", r.modulus, "Pa", r.uncertainty,
                       f"slope of mean wall stress vs axial strain over {r.fit.n} records (R^2 = {r.fit.r2:.4f})")


def shear_modulus(scenario: Scenario, results, stage: str = "shear", skip: float = 0.1) -> Measurement:
    """``G = d tau / d gamma`` of a shear stage [Pa] (uncertainty: see module doc)."""
    r = shear_record(scenario, results, stage, skip)
    return Measurement("shear_modulus", r.modulus, "Pa", r.uncertainty,
                       f"slope of wall shear stress vs shear strain over {r.fit.n} records (R^2 = {r.fit.r2:.4f})")


def isotropic_moduli(m: float, g: float, dm: float = 0.0, dg: float = 0.0) -> tuple[Measurement, Measurement]:
    """Young's modulus and Poisson ratio of an isotropic solid with constrained modulus ``m`` and
    shear modulus ``g``: ``E = G (3M - 4G) / (M - G)``, ``nu = (M - 2G) / (2 (M - G))``.

    Uncertainties ``dm``, ``dg`` are propagated to first order (independent errors).
    """
    if not m > g > 0:
        nan = math.nan
        note = f"undefined: needs M > G > 0 (M = {m:.4g}, G = {g:.4g})"
        return Measurement("youngs_modulus", nan, "Pa", None, note), Measurement("poisson_ratio", nan, "1", None, note)
    e = g * (3 * m - 4 * g) / (m - g)
    nu = (m - 2 * g) / (2 * (m - g))
    de_dm, de_dg = -g * g / (m - g) ** 2, (3 * m * m - 8 * m * g + 4 * g * g) / (m - g) ** 2
    dnu_dm, dnu_dg = g / (2 * (m - g) ** 2), -m / (2 * (m - g) ** 2)
    return (Measurement("youngs_modulus", e, "Pa", math.hypot(de_dm * dm, de_dg * dg), "G (3M - 4G) / (M - G)"),
            Measurement("poisson_ratio", nu, "1", math.hypot(dnu_dm * dm, dnu_dg * dg), "(M - 2G) / (2 (M - G))"))


def from_youngs_poisson(e: float, nu: float) -> tuple[float, float]:
    """Constrained and shear modulus ``(M, G)`` of an isotropic solid with ``E``, ``nu``."""
    return e * (1 - nu) / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


def measure_moduli(scenario: Scenario, results, strain_stage: str = "strain", shear_stage: str = "shear",
                   skip: float = 0.1) -> list[Measurement]:
    """M, G, E and nu of a moduli run (stages ``strain_stage`` and ``shear_stage``)."""
    m = constrained_modulus(scenario, results, strain_stage, skip)
    g = shear_modulus(scenario, results, shear_stage, skip)
    return [m, g, *isotropic_moduli(m.value, g.value, m.uncertainty or 0.0, g.uncertainty or 0.0)]


def paper_reference(stress: float, rtol: float = 1e-6) -> dict[str, float] | None:
    """The paper's E, nu (and the M, G they imply) at ``stress`` [Pa], or None if it has none there."""
    for s, (e, nu) in PAPER_MODULI.items():
        if abs(stress - s) <= rtol * s:
            m, g = from_youngs_poisson(e, nu)
            return {"youngs_modulus": e, "poisson_ratio": nu, "constrained_modulus": m, "shear_modulus": g}
    return None


# ============================================================================ scaling
@dataclass(frozen=True)
class PowerLaw:
    """``modulus = prefactor * sigma^exponent``: the straight line of ``log modulus`` against
    ``log sigma``, whose slope is the exponent (with that fit's confidence interval)."""

    fit: LinearFit

    @property
    def exponent(self) -> float:
        return self.fit.slope

    @property
    def half_width(self) -> float:
        return self.fit.half_width

    @property
    def prefactor(self) -> float:
        return math.exp(self.fit.intercept)

    @property
    def n(self) -> int:
        return self.fit.n

    @property
    def interval(self) -> tuple[float, float]:
        return self.fit.interval

    def contains(self, value: float) -> bool:
        """Is ``value`` inside the exponent's confidence interval?"""
        lo, hi = self.interval
        return lo <= value <= hi


def power_law(stress, modulus, confidence: float = CONFIDENCE) -> PowerLaw:
    """Fit ``log modulus = n log sigma + c`` (``scipy.stats.linregress``); t-interval of ``n``
    with ``len - 2`` degrees of freedom (expect ``n ~ 1/3`` for Hertzian contacts at fixed Z).

    Raises
    ------
    ValueError
        With fewer than 3 (stress, modulus) pairs or a non-positive value.
    """
    s, m = np.asarray(stress, float), np.asarray(modulus, float)
    ok = np.isfinite(s) & np.isfinite(m)
    s, m = s[ok], m[ok]
    if np.any(s <= 0) or np.any(m <= 0):
        raise ValueError("a power law needs positive stresses and moduli")
    return PowerLaw(linear_fit(np.log(s), np.log(m), confidence))
