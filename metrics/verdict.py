"""The one vocabulary of verdicts: what a judging function says of a number, and the tolerance it judges by.

Judging is the work of metrics (a measurement against a reference, an engine against another, a run
against its health bounds), so the vocabulary lives here, a leaf every layer above may import: the
reports render a :class:`Verdict` (the first screen counts it by :attr:`Verdict.kind`, the HTML table
colours a row by :func:`css_class`), the studies and the command line count failures by it.

A verdict has a *word* (what the reader sees: "agree", "stable", "bracketed", "too coarse", ...), a
*kind* (:class:`Kind`: pass, FAIL, or not judged) and a *reason* (why it is not a plain pass; ''
for none). :data:`WORDS` is the one table of words and their kinds; a word not in it (a run status
such as "not installed", a study's own "not measured") is not judged. Tables keep the word in their
``verdict`` column, so every results.json keeps the words it always had.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum


class Kind(StrEnum):
    """How a verdict counts on the first screen."""

    PASS = "pass"
    FAIL = "FAIL"
    NOT_JUDGED = "not judged"


#: every verdict word of the harness, with its kind and its HTML class (``reports.html`` colours rows by it):
#: the words of the judging functions (pairs, packings, invariance, stability, resonance, regress), and
#: the run statuses a first screen shows for a run that gave no result (``demxval.status.Status``)
WORDS: dict[str, tuple[Kind, str]] = {
    "pass": (Kind.PASS, "pass"),
    "agree": (Kind.PASS, "pass"),
    "stable": (Kind.PASS, "pass"),
    "ok": (Kind.PASS, "pass"),
    "bracketed": (Kind.PASS, "pass"),
    "converged": (Kind.PASS, "pass"),
    "contains Hertz": (Kind.PASS, "pass"),
    "FAIL": (Kind.FAIL, "fail"),
    "disagree": (Kind.FAIL, "fail"),
    "unstable": (Kind.FAIL, "fail"),
    "blew up": (Kind.FAIL, "fail"),
    "failed": (Kind.FAIL, "fail"),
    "timeout": (Kind.FAIL, "fail"),
    "unreadable": (Kind.FAIL, "fail"),
    "error": (Kind.FAIL, "fail"),
    "not converged": (Kind.FAIL, "fail"),
    "misses Hertz": (Kind.FAIL, "fail"),
    # a pair scene whose ok run measured nothing (the bodies never touch, the record too short): a mistake
    # in the scene, which the first screen must show (issue 18)
    "unmeasurable": (Kind.FAIL, "fail"),
    "agree, not converged": (Kind.NOT_JUDGED, "approx"),
    "approximated": (Kind.NOT_JUDGED, "approx"),
    "inconclusive": (Kind.NOT_JUDGED, "approx"),
    "too coarse": (Kind.NOT_JUDGED, "info"),
    "no reference": (Kind.NOT_JUDGED, "info"),
    "info": (Kind.NOT_JUDGED, "info"),
    "not run": (Kind.NOT_JUDGED, "skip"),
    "not installed": (Kind.NOT_JUDGED, "skip"),
    "unsupported": (Kind.NOT_JUDGED, "skip"),
    "skipped": (Kind.NOT_JUDGED, "skip"),
}


#: verdicts that make the exit status of ``demxval report`` / ``demxval run`` 1 as a failed run does: the run
#: ended ok but its scene measured nothing (the bodies never touch), a mistake in the scene, not a finding
#: about an engine. Every other FAIL is a finding the report shows; the exit status counts only these.
EXIT_FAILURES = frozenset({"unmeasurable"})


def kind_of(word: str) -> Kind:
    """The :class:`Kind` of a verdict word (not judged for a word outside :data:`WORDS`)."""
    return WORDS.get(str(word), (Kind.NOT_JUDGED, ""))[0]


def css_class(word: str) -> str:
    """The HTML class of a row with this verdict word ('' for a word outside :data:`WORDS`)."""
    return WORDS.get(str(word), (Kind.NOT_JUDGED, ""))[1]


@dataclass(frozen=True)
class Verdict:
    """What a judging function says: its word, the kind the word counts as, and why.

    Attributes
    ----------
    kind : Kind
        Pass, FAIL or not judged (from :data:`WORDS` when built by :func:`verdict`).
    word : str
        What the reader sees ("agree", "unstable", "too coarse", ...).
    reason : str
        Why it is not a plain pass ('' for none): a miss and its size, an approximation, a reference
        outside its domain.
    """

    kind: Kind
    word: str
    reason: str = ""

    @property
    def passed(self) -> bool:
        return self.kind is Kind.PASS

    @property
    def failed(self) -> bool:
        return self.kind is Kind.FAIL

    def __str__(self) -> str:
        return self.word


def verdict(word: str, reason: str = "") -> Verdict:
    """The :class:`Verdict` of a word of :data:`WORDS` (its kind from there), with a reason."""
    return Verdict(kind_of(word), str(word), reason)


@dataclass(frozen=True)
class Tolerance:
    """A relative tolerance, where it applies, and why it has that size."""

    name: str
    rel: float
    applies: str
    why: str
    #: the verdict applies only at or below this timestep, as a fraction of the Hertz time
    max_dt_fraction: float | None = None
    #: ``rel`` is an absolute bound (same unit as the quantity) rather than a relative one
    absolute: bool = False

    def holds(self, difference: float) -> bool:
        """Is a (relative, or if ``absolute`` plain) difference within the tolerance?"""
        return abs(difference) <= self.rel


def judge(difference: float, tolerance: Tolerance | None, missing: str = "info") -> Verdict:
    """A difference against a tolerance: "pass" within it, "FAIL" outside (the reason gives both).

    Without a tolerance the verdict is "info" (shown, not judged); a difference that is not a finite
    number is ``missing`` ("info": nothing to judge; "FAIL" where a value was owed).
    """
    if tolerance is None:
        return verdict("info")
    if difference is None or not math.isfinite(difference):
        return verdict(missing, f"no finite difference to judge against {tolerance.name}")
    if tolerance.holds(difference):
        return verdict("pass")
    return verdict("FAIL", f"|{difference:.3g}| > {tolerance.rel:g} ({tolerance.name})")
