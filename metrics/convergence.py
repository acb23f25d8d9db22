"""Convergence of a discretised result: the observed order of accuracy."""

from __future__ import annotations

import numpy as np


def observed_order(dts: np.ndarray, errors: np.ndarray, floor: float = 1e-12) -> float:
    """Slope of log|error| against log dt (least squares), over points above round-off."""
    keep = np.abs(errors) > floor
    if keep.sum() < 3:
        return float("nan")
    slope, _ = np.polyfit(np.log(dts[keep]), np.log(np.abs(errors[keep])), 1)
    return float(slope)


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


def dt_convergence(dts, values, tolerance: float, ratio: float = 2.0) -> list[dict]:
    """Is a metric converged in the timestep, at each dt of a series of halvings?

    At dt, with the result at dt / ``ratio`` in the series: the change
    ``|m(dt) - m(dt/ratio)| / |m(dt/ratio)|`` within ``tolerance`` ("dt/2"). At the finest dt, from
    the two coarser ones: the observed order ``p = log(|m(4dt) - m(2dt)| / |m(2dt) - m(dt)|) / log(ratio)``
    and Richardson's estimate of m(dt)'s own error, ``|m(dt) - m(2dt)| / (ratio^p - 1)``, within
    ``tolerance`` ("richardson"); without three points, or with no positive order, it is unknown.

    Returns
    -------
    list of dict
        Per dt (in the given order): ``dt``, ``converged`` (True, False or None: unknown),
        ``error_estimate`` (relative), ``how``.
    """
    dts, values = np.asarray(dts, float), np.asarray(values, float)
    by = {float(d): float(v) for d, v in zip(dts, values)}
    out = []
    for d in dts:
        d = float(d)
        finer = next((by[k] for k in by if np.isclose(k, d / ratio, rtol=1e-6)), None)
        if finer is not None:
            est = abs(by[d] - finer) / abs(finer) if finer else float("nan")
            out.append({"dt": d, "converged": bool(est <= tolerance), "error_estimate": est, "how": "dt/2"})
            continue
        c1 = next((by[k] for k in by if np.isclose(k, d * ratio, rtol=1e-6)), None)
        c2 = next((by[k] for k in by if np.isclose(k, d * ratio**2, rtol=1e-6)), None)
        if c1 is None or c2 is None or by[d] - c1 == 0.0 or c2 - c1 == 0.0:
            out.append({"dt": d, "converged": None, "error_estimate": float("nan"), "how": "unknown"})
            continue
        p = float(np.log(abs(c2 - c1) / abs(c1 - by[d])) / np.log(ratio))
        if not p > 0:
            out.append({"dt": d, "converged": False, "error_estimate": float("nan"),
                        "how": f"richardson: no convergence (observed order {p:.2f})"})
            continue
        _, err = richardson(c1, by[d], p, ratio)
        est = err / abs(by[d]) if by[d] else float("nan")
        out.append({"dt": d, "converged": bool(est <= tolerance), "error_estimate": est,
                    "how": f"richardson (observed order {p:.2f})"})
    return out
