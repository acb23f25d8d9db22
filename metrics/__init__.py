"""Metrics: named measurements of engine records, their theory references and comparisons."""

from .base import Comparison, Measurement, relative_error

_CONTACT = ("compare", "measure_contact", "reference_for")


def __getattr__(name: str):
    """The contact metrics, imported on first use: they bring the theory references (scipy.integrate,
    0.4 s), which ``demxval validate`` (metrics.convergence, metrics.verdict) never needs."""
    if name in _CONTACT:
        from . import contact

        return getattr(contact, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Comparison", "Measurement", "relative_error", "compare", "measure_contact", "reference_for"]
