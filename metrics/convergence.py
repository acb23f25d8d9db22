"""Convergence of a discretised result: the observed order of accuracy, and a dt against dt/2 check."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Measurement


def observed_order(dts: np.ndarray, errors: np.ndarray, floor: float = 1e-12) -> float:
    """Slope of log|error| against log dt (least squares), over points above round-off."""
    keep = np.abs(errors) > floor
    if keep.sum() < 3:
        return float("nan")
    slope, _ = np.polyfit(np.log(dts[keep]), np.log(np.abs(errors[keep])), 1)
    return float(slope)


@dataclass(frozen=True)
class TimestepCheck:
    """The same quantity at ``dt`` and ``dt/2``: relative difference, its uncertainty, the verdict.

    ``difference = (coarse - fine) / fine``; ``uncertainty`` its 1 sigma from the two
    measurements' (independent); ``verdict`` is ``"converged"`` when the 95 % upper bound
    ``|difference| + 1.96 uncertainty`` is within ``rtol``, ``"not converged"`` when even the lower
    bound ``|difference| - 1.96 uncertainty`` exceeds it, ``"inconclusive"`` otherwise (the
    measurements are too noisy to tell at that tolerance).
    """

    name: str
    coarse: float
    fine: float
    difference: float
    uncertainty: float
    rtol: float
    verdict: str

    @property
    def converged(self) -> bool:
        """The verdict is "converged" (its 95 % upper bound within the tolerance)."""
        return self.verdict == "converged"


def timestep_check(coarse: Measurement, fine: Measurement, rtol: float, z: float = 1.96) -> TimestepCheck:
    """Compare one measurement (e.g. a peak frequency) at ``dt`` (``coarse``) and ``dt/2`` (``fine``).

    ``d = (x_dt - x_dt/2) / x_dt/2``, ``u(d) = sqrt(u_dt^2 + u_dt/2^2) / |x_dt/2|`` (first order,
    the ratio's dependence on ``x_dt/2`` in the denominator neglected: ``d << 1``); verdict as in
    :class:`TimestepCheck` with ``rtol`` from ``reports/tolerances.py`` (``TIMESTEP_PEAK`` for
    peak frequencies). For a second-order integrator the error at ``dt/2`` is a quarter of that
    at ``dt``, so ``d`` is ~3/4 of the coarse run's own error.

    Raises
    ------
    ValueError
        Different names or units, a zero fine value, a non-positive tolerance.
    """
    if coarse.unit != fine.unit or coarse.name != fine.name:
        raise ValueError(f"compare like with like: {coarse.name} [{coarse.unit}] vs {fine.name} [{fine.unit}]")
    if fine.value == 0 or not math.isfinite(fine.value) or not math.isfinite(coarse.value):
        raise ValueError(f"the dt/2 value must be finite and non-zero, got {fine.value}")
    if not rtol > 0:
        raise ValueError(f"rtol must be > 0, got {rtol}")
    d = (coarse.value - fine.value) / fine.value
    u = math.hypot(coarse.uncertainty or 0.0, fine.uncertainty or 0.0) / abs(fine.value)
    return TimestepCheck(coarse.name, coarse.value, fine.value, d, u, rtol, check_verdict(d, u, rtol, z))


def check_verdict(d: float, u: float, rtol: float, z: float = 1.96) -> str:
    """"converged" if ``|d| + z u <= rtol``, "not converged" if ``|d| - z u > rtol``, else "inconclusive"."""
    return "converged" if abs(d) + z * u <= rtol else "not converged" if abs(d) - z * u > rtol else "inconclusive"


def cost_to_reach(cost: np.ndarray, errors: np.ndarray, level: float) -> tuple[float, str]:
    """The cost at which ``|error|`` falls to ``level``, along a series ordered from the coarsest
    discretisation to the finest (not by cost: a timing can be noisy, the refinement is not).

    Between the two points that bracket ``level`` (the first one at or below it, and the one
    before), log|error| is interpolated linearly in log(cost), i.e. a local power law.

    Returns
    -------
    (cost, how) : (float, str)
        ``how`` is "interpolated", "at most" (the cheapest point is already below: its cost, an
        upper bound) or "not reached" (cost nan; no point of the series gets there).
    """
    c, e = np.asarray(cost, float), np.abs(np.asarray(errors, float))
    keep = np.isfinite(c) & np.isfinite(e) & (c > 0)
    c, e = c[keep], e[keep]
    below = np.flatnonzero(e <= level)
    if not len(below):
        return float("nan"), "not reached"
    k = int(below[0])
    if k == 0:
        return float(c[0]), "at most"
    if e[k] <= 0.0:
        return float(c[k]), "at most"
    t = (np.log(e[k - 1]) - np.log(level)) / (np.log(e[k - 1]) - np.log(e[k]))
    return float(np.exp(np.log(c[k - 1]) + t * (np.log(c[k]) - np.log(c[k - 1])))), "interpolated"


def richardson(coarse: float, fine: float, order: float, ratio: float = 2.0) -> tuple[float, float]:
    """Richardson extrapolation of two results at steps h and h / ``ratio`` with error ~ h^``order``.

    Returns the extrapolated value ``fine + (fine - coarse) / (ratio^order - 1)`` and the error
    estimate of ``fine``, ``|fine - coarse| / (ratio^order - 1)``.
    """
    if not order > 0:
        raise ValueError(f"Richardson extrapolation needs a positive order, got {order!r}")
    k = ratio**order - 1.0
    return fine + (fine - coarse) / k, abs(fine - coarse) / k


#: how close (relative) two timesteps must be to count as the same dt of a series: far above the
#: round-off of a dt computed as a fraction of a contact time (~1e-16), far below any real refinement
DT_MATCH = 1e-6


def same_dt(a: float, b: float, rtol: float = DT_MATCH) -> bool:
    """Are two timesteps the same step of a series? Relative only: a timestep of 1e-9 s is not 0.

    (``np.isclose``'s default ``atol = 1e-8`` made every dt below ~2e-8 s "equal" to its own half.)
    """
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def _run_at(by: dict, target: float) -> float | None:
    """The dt of the series that is ``target`` (None if none)."""
    return next((k for k in by if same_dt(k, target)), None)


def dt_convergence(dts, values, tolerance: float, ratio: float = 2.0) -> list[dict]:
    """Is a metric converged in the timestep, at each dt of a series of refinements by ``ratio``?

    At dt, with the result at dt / ``ratio`` in the series: the change
    ``|m(dt) - m(dt/ratio)| / |m(dt/ratio)|`` within ``tolerance`` ("dt/2"). At the finest dt, from
    the two coarser ones: the observed order ``p = log(|m(4dt) - m(2dt)| / |m(2dt) - m(dt)|) / log(ratio)``
    and Richardson's estimate of m(dt)'s own error, ``|m(dt) - m(2dt)| / (ratio^p - 1)``, within
    ``tolerance`` ("richardson"); without three points, or with no positive order, it is unknown.
    Timesteps are matched relatively (:func:`same_dt`), so the answer does not depend on the unit
    or the size of dt, and a run is never its own finer run.

    Returns
    -------
    list of dict
        Per dt (in the given order): ``dt``, ``converged`` (True, False or None: unknown),
        ``error_estimate`` (relative), ``how``, ``against`` (the other timesteps of the series the
        verdict rests on: the finer one, or the two coarser ones of a Richardson triple; empty when unknown).
    """
    if not ratio > 1:
        raise ValueError(f"a refinement ratio must be > 1, got {ratio!r}")
    dts, values = np.asarray(dts, float), np.asarray(values, float)
    by = {float(d): float(v) for d, v in zip(dts, values)}
    return [_one_dt(by, float(d), tolerance, ratio) for d in dts]


def _one_dt(by: dict, d: float, tolerance: float, ratio: float) -> dict:
    finer = _run_at(by, d / ratio)
    if finer is not None:
        f = by[finer]
        est = abs(by[d] - f) / abs(f) if f else float("nan")
        return {"dt": d, "converged": bool(est <= tolerance), "error_estimate": est, "how": f"dt/{ratio:g}",
                "against": (finer,)}
    k1, k2 = _run_at(by, d * ratio), _run_at(by, d * ratio**2)
    unknown = {"dt": d, "converged": None, "error_estimate": float("nan"), "how": "unknown", "against": ()}
    if k1 is None or k2 is None:
        return unknown
    c1, c2 = by[k1], by[k2]
    if by[d] - c1 == 0.0 or c2 - c1 == 0.0:
        return unknown
    p = float(np.log(abs(c2 - c1) / abs(c1 - by[d])) / np.log(ratio))
    if not p > 0:
        return {"dt": d, "converged": False, "error_estimate": float("nan"),
                "how": f"richardson: no convergence (observed order {p:.2f})", "against": (k1, k2)}
    _, err = richardson(c1, by[d], p, ratio)
    est = err / abs(by[d]) if by[d] else float("nan")
    return {"dt": d, "converged": bool(est <= tolerance), "error_estimate": est,
            "how": f"richardson (observed order {p:.2f})", "against": (k1, k2)}


def timestep_warnings(scenario, hertz_fraction: float, rayleigh_fraction: float) -> list[str]:
    """Why a scene's timestep is coarse, in words (empty when it is not): dt above ``hertz_fraction`` of
    its shortest Hertz contact time, or, where no contact time is known (nothing approaches at t = 0),
    above ``rayleigh_fraction`` of its Rayleigh time. A scene marked ``timestep.stability_study`` is coarse
    on purpose and gets none. (The fractions: ``reports/tolerances.py``, ``COARSE_TIMESTEP`` and
    ``COARSE_RAYLEIGH``.)"""
    if scenario.timestep.stability_study:
        return []
    dt = scenario.dt
    try:
        t_c = scenario.hertz_time()
    except (ValueError, ZeroDivisionError, ArithmeticError):
        t_c = math.nan
    if math.isfinite(t_c) and t_c > 0:
        if dt > hertz_fraction * t_c * (1 + DT_MATCH):
            return [f"dt = {dt:.4g} s is T_c/{t_c / dt:.3g} ({dt / scenario.rayleigh_time():.3g} T_Rayleigh): coarser "
                    f"than T_c/{1 / hertz_fraction:.0f}, where even an exact second-order engine misses the "
                    "closed-form tolerances by far (the report calls a miss 'too coarse' only where the timestep "
                    "explains it); they hold from T_c/50 on elastic contacts (timestep.fraction = 0.02, of = \"hertz\"), "
                    "damped ones need finer (the report says which dt)"]
        return []
    t_r = scenario.rayleigh_time()
    if dt > rayleigh_fraction * t_r * (1 + DT_MATCH):
        return [f"dt = {dt:.4g} s is {dt / t_r:.3g} T_Rayleigh: above {rayleigh_fraction:g} T_Rayleigh, close to where "
                "packings blow up (docs/findings/stability.md)"]
    return []
