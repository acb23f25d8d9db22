"""Every third-party import is declared in pyproject.toml: deptry over the package, tests and bench.

deptry reads the declarations and the imports, so an undeclared module fails here whatever is
installed on the machine (pint was missed for months because it was installed by hand). Its
configuration ([tool.deptry] in pyproject.toml) says which modules are run by other interpreters
than ours (YADE's, under Debian's python3).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _deptry(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    exe = shutil.which("deptry")
    if exe is None:
        pytest.fail("deptry is not installed: it is in the [test] extra (pip install -e '.[test]')")
    return subprocess.run([exe, ".", "--no-ansi", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_deptry_finds_no_dependency_issue():
    proc = _deptry()
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_deptry_names_a_dependency_removed_from_pyproject(tmp_path):
    """The check can fail: pyproject.toml without pint makes deptry name pint and scenarios/units.py."""
    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'^\s*"pint[>=<]', text, re.M), "pint is no longer declared: update this test"
    stripped = tmp_path / "pyproject.toml"
    stripped.write_text(re.sub(r'^\s*"pint[>=<][^\n]*\n', "", text, flags=re.M))
    proc = _deptry("--config", str(stripped))
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    # DEP001 (missing) where pint is not installed, DEP003 (only transitive) where something brought it
    assert re.search(r"scenarios/units\.py:\d+:\d+: DEP00[13] 'pint' imported but", out), out


def test_every_declared_distribution_is_installed():
    """What pyproject.toml declares (with the extras setup.sh installs) is importable here."""
    from importlib.metadata import PackageNotFoundError, version

    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = proj["dependencies"] + [r for g in ("test", "pybullet") for r in proj["optional-dependencies"][g]]
    missing = []
    for req in reqs:
        name = re.match(r"[A-Za-z0-9_.-]+", req).group(0)
        try:
            version(name)
        except PackageNotFoundError:
            missing.append(name)
    assert not missing, f"declared but not installed in {sys.executable}: {missing} (run scripts/setup.sh)"
