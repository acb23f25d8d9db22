"""docs/api.md: its example script runs (on LIGGGHTS), and the API is the command line's path."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from demxval import api

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 1, "docs/api.md has one example script"
    return blocks[0]


@pytest.mark.liggghts
def test_the_documented_example_runs(liggghts, tmp_path):
    script = tmp_path / "example.py"
    script.write_text(example())
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "drop-e0 refused: contact.damping.restitution" in proc.stdout
    assert (tmp_path / "drop-report" / "report.html").exists() and (tmp_path / "drop-report" / "results.csv").exists()


def test_api_names_are_documented():
    text = DOC.read_text()
    for name in ("load", "assess", "run", "read_report", "Report", "run_matrix", "Cell", "run_scenario", "evaluate",
                 "reference_for", "measure_contact", "compare", "write_pair_report"):
        assert name in api.__all__ and f"`{name}" in text, name
