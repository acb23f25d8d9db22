"""What machine and software produced a report (:mod:`demxval.machine`, which the runs' provenance shares)."""

from ..machine import cpu_model, machine_info  # noqa: F401
