"""What machine and software produced a run or a report (a leaf: imports nothing of demxval, so the
execution layer records it in every run's provenance and the reports print it)."""

from __future__ import annotations

import os
import platform
import sys
import time
from importlib.metadata import version


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (or the platform's guess)."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_info() -> dict:
    """CPU, cores, OS, Python and demxval version, and the time of the report."""
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "demxval": version("demxval"),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
