"""The one vocabulary of run statuses: what happened when the harness asked an engine for a run.

A leaf module (it imports nothing of demxval): the adapters set a status, the execution layer keeps
or reruns a run by it, the studies and the command line count failures by it, the reports show it.
:class:`Status` is a ``str`` enum whose values are the words stored in every run store's
``record.json`` (``"ok"``, ``"blew up"``, ...): a stored record reads back unchanged, and a status
compares equal to its word (``Status.OK == "ok"``), so a table of statuses is a table of words.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """A run's status (the value is the word stored in ``record.json``)."""

    #: ran to its end and passed every health check (``demxval.metrics.health``)
    OK = "ok"
    #: the engine, a runner's watchdog or a health check found the run diverging; a result too
    #: (what the engine does on this input), kept in the store
    BLEW_UP = "blew up"
    #: the engine could not start, or exited with an error
    FAILED = "failed"
    #: killed at its timeout, or stopped itself at its wall-clock budget
    TIMEOUT = "timeout"
    #: ran, but its outputs (or a stored run's files) could not be read back
    UNREADABLE = "unreadable"
    #: the scene uses a feature or a value the engine does not support: never started
    UNSUPPORTED = "unsupported"
    #: the engine is not found on this machine: never started
    NOT_INSTALLED = "not installed"

    @property
    def final(self) -> bool:
        """A run kept in the store as final: rerunning it would give the same (ok, or a blow-up).
        Failed, timed-out and unreadable runs are rerun next time."""
        return self in (Status.OK, Status.BLEW_UP)

    @property
    def failed(self) -> bool:
        """A run that was attempted here and gave no usable result (``demxval report`` exits 1).
        "not installed" and "unsupported" are not failures: no engine was started, the machine or
        the scene ruled the run out beforehand."""
        return self in (Status.FAILED, Status.TIMEOUT, Status.UNREADABLE, Status.BLEW_UP)

    @property
    def ran(self) -> bool:
        """An engine was started for this run (every status but not installed and unsupported)."""
        return self not in (Status.UNSUPPORTED, Status.NOT_INSTALLED)


def status_of(word: str) -> Status:
    """The :class:`Status` of a stored word; ``ValueError`` naming the known ones for any other."""
    try:
        return Status(word)
    except ValueError:
        raise ValueError(f"unknown run status {word!r}; known: {', '.join(s.value for s in Status)}") from None
