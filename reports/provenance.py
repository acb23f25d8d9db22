"""What machine and software produced a report (:mod:`demxval.machine`, which the runs' provenance shares)."""

from ..machine import machine_info  # noqa: F401 - the reports' name for it
