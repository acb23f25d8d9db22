"""A plain ``pip install .`` into a new virtual environment (no system site packages) gives a
working package: ``demxval validate``, ``demxval engines`` and an import of every module.

This is the install check of a fresh machine: whatever was pip-installed by hand here is not in
that environment, so a module the package imports but pyproject.toml does not declare fails
the import (deptry, tests/test_dependencies.py, catches it from the declarations; this catches it
from a real install, and catches a package file that the build leaves out). The source copied is
what git tracks (plus new files not ignored), so a file that exists only in this checkout's
working tree is not there either. Wheels come from pip's cache when this machine has them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: imports every module of the installed package and says where the package came from
IMPORT_ALL = """
import importlib, pkgutil, sys
import demxval
bad = []
names = [m.name for m in pkgutil.walk_packages(demxval.__path__, "demxval.")]
for name in names:
    try:
        importlib.import_module(name)
    except Exception as exc:
        bad.append(f"{name}: {type(exc).__name__}: {exc}")
print(demxval.__file__)
print(len(names), "modules")
print("\\n".join(bad))
sys.exit(1 if bad else 0)
"""


def _source_copy(dest: Path) -> Path:
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


def _clean_env(env_dir: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "PIP_"))}
    env.update(PATH=f"{env_dir / 'bin'}{os.pathsep}{env['PATH']}", PYTHONNOUSERSITE="1", VIRTUAL_ENV=str(env_dir))
    return env


@pytest.mark.slow
def test_plain_install_in_a_new_virtual_environment(tmp_path):
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git checkout to know which files are the source")
    src = _source_copy(tmp_path / "src")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True, system_site_packages=False, clear=True).create(env_dir)
    env, py = _clean_env(env_dir), env_dir / "bin" / "python"
    work = tmp_path / "elsewhere"  # not the checkout: nothing importable from the current folder
    work.mkdir()

    def run(*argv, timeout=600):
        proc = subprocess.run([str(a) for a in argv], cwd=work, env=env, capture_output=True, text=True,
                              timeout=timeout)
        assert proc.returncode == 0, f"{' '.join(map(str, argv))} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        return proc.stdout

    run(py, "-m", "pip", "install", "-q", "--no-compile", "--disable-pip-version-check", src, timeout=900)
    out = run(env_dir / "bin" / "demxval", "validate", "pair-elastic")
    assert "pair-elastic: ok" in out
    out = run(env_dir / "bin" / "demxval", "engines")
    assert "liggghts" in out and "pybullet" in out
    out = run(py, "-c", IMPORT_ALL)
    where = Path(out.splitlines()[0]).resolve()
    assert env_dir.resolve() in where.parents, f"demxval imported from {where}, not from the new environment"
    assert sys.prefix not in str(where)
