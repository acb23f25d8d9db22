"""One two-body record against its theory, whatever happens: measurements, comparisons, and in words
what could not be measured or referenced, and what to change (never an exception for the scene or
the record; :func:`evaluate`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..adapters.results import Results
from ..scenarios import Scenario
from .base import Comparison
from .contact import ContactMetrics, ContactReference, compare, measure_contact, reference_for, two_bodies


@dataclass(frozen=True, eq=False)
class ContactEvaluation:
    """What :func:`evaluate` found.

    Attributes
    ----------
    reference : ContactReference or None
        The scene's theory (None: ``reference_problem`` says why).
    measured : ContactMetrics or None
        What the record gave (None: ``problem`` says why); partial when ``problem`` is set and
        it is not None (a record that ends in contact still has its peaks).
    comparisons : tuple of Comparison
        Each measurement against its reference (``outside`` where the reference does not hold).
    problem : str
        Why the record could not be measured in full, and what to change ('' when it was).
    reference_problem : str
        Why there is no reference at all ('' when there is one).
    """

    scenario: Scenario
    reference: ContactReference | None
    measured: ContactMetrics | None
    comparisons: tuple[Comparison, ...] = field(default=())
    problem: str = ""
    reference_problem: str = ""


def reference_or_reason(scenario: Scenario) -> tuple[ContactReference | None, str]:
    """:func:`reference_for`, or None and why not (a scene that is not two bodies, bodies that never touch)."""
    try:
        return reference_for(scenario), ""
    except (ValueError, RuntimeError) as exc:
        return None, f"no reference: {exc}"


def run_longer(scenario: Scenario, reference: ContactReference | None) -> str:
    """What to change when a record ends in contact: the duration that covers the reference's contact."""
    now = scenario.run.duration if scenario.run is not None else None
    if reference is None or not reference.history.finished:
        return "run longer (the reference contact does not end either: e = 0 with the tensile force allowed)"
    end = reference.approach.time + reference.history.duration
    want = 1.25 * end
    return (f"run longer: the reference contact ends {end:.4g} s after the start, the run lasts "
            f"{now:.4g} s; set run.duration >= {want:.3g} s" if now is not None else
            f"run longer: the reference contact ends {end:.4g} s after the start")


def evaluate(scenario: Scenario, results: Results, reference: ContactReference | None = None) -> ContactEvaluation:
    """Measure a record and compare it with the scene's theory, without raising for the scene or the record.

    Parameters
    ----------
    scenario : Scenario
        Any scene (single-contact metrics need two bodies; others get a ``problem`` saying so).
    results : Results
        Its record.
    reference : ContactReference, optional
        The scene's theory if already built (a matrix shares one per scene).

    Returns
    -------
    ContactEvaluation
        A record that ends in contact keeps the peaks it holds, with ``problem`` saying to run
        longer and how long; a reference that does not exist (or does not hold for a metric)
        leaves those metrics without an error, and says why.
    """
    try:
        two_bodies(scenario)
    except ValueError as exc:
        return ContactEvaluation(scenario, None, None, problem=f"not measured: {exc}")
    ref_problem = ""
    if reference is None:
        reference, ref_problem = reference_or_reason(scenario)
    try:
        measured = measure_contact(scenario, results, partial=True)
    except (ValueError, KeyError) as exc:
        advice = run_longer(scenario, reference) if "ends in contact" in str(exc) else ""
        return ContactEvaluation(scenario, reference, None, (), _joined(str(exc), advice), ref_problem)
    problem = _joined(measured.incomplete, run_longer(scenario, reference)) if measured.incomplete else ""
    comparisons = tuple(compare(measured, reference)) if reference is not None else ()
    return ContactEvaluation(scenario, reference, measured, comparisons, problem, ref_problem)


def _joined(what: str, advice: str) -> str:
    what = what.split(": run longer")[0]
    return f"{what}; {advice}" if advice else what
