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
    verdict = ("converged" if abs(d) + z * u <= rtol else "not converged" if abs(d) - z * u > rtol
               else "inconclusive")
    return TimestepCheck(coarse.name, coarse.value, fine.value, d, u, rtol, verdict)
