"""The scenario is validated once per run on the serial and pool backends (in the harness: its
workers trust the prepared cell), and twice on Dask (a remote worker checks the key itself); a
run's record and results reach the harness without a detour through JSON on the serial backend."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

#: counts every validation of a whole Scenario, in whichever process (the harness and the pool
#: workers it starts inherit PYTHONPATH), one line per validation in $DEMXVAL_TEST_COUNT
SITECUSTOMIZE = textwrap.dedent("""
    import os

    from pydantic import BaseModel

    _path = os.environ["DEMXVAL_TEST_COUNT"]

    def _counting(name):
        orig = getattr(BaseModel, name).__func__

        def wrapped(cls, *args, **kwargs):
            if cls.__name__ == "Scenario":
                with open(_path, "a") as f:
                    f.write(f"{os.getpid()} {name}\\n")
            return orig(cls, *args, **kwargs)

        setattr(BaseModel, name, classmethod(wrapped))

    for _name in ("model_validate", "model_validate_json"):
        _counting(_name)
""")

HARNESS = textwrap.dedent("""
    import sys
    from demxval.matrix import Cell, run_matrix
    from demxval.scenarios import load_scenario

    sc = load_scenario("pair-elastic")
    outs = run_matrix([Cell(sc, "pybullet")], sys.argv[2], 120, backend=sys.argv[1], workers=1, quiet=True)
    assert outs[0].ok and not outs[0].reused, outs[0].record
    print(outs[0].provenance["backend"])
""")


def _validations(tmp_path: Path, backend: str) -> list[str]:
    (tmp_path / "site").mkdir(exist_ok=True)
    (tmp_path / "site" / "sitecustomize.py").write_text(SITECUSTOMIZE)
    count = tmp_path / f"count-{backend}.txt"
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site"), "DEMXVAL_TEST_COUNT": str(count)}
    out = subprocess.run([sys.executable, "-c", HARNESS, backend, str(tmp_path / f"store-{backend}")], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == backend
    return count.read_text().splitlines() if count.exists() else []


@pytest.mark.parametrize("backend", ["serial", "pool"])
def test_scenario_validated_once_per_run(pybullet, tmp_path, backend):
    lines = _validations(tmp_path, backend)
    assert len(lines) == 1, lines  # the harness's load_scenario; the worker trusts its prepared cell


def test_counter_sees_a_worker_that_validates(pybullet, tmp_path):
    """The count is not blind to worker processes: a Dask worker (another process, untrusted)
    validates the scene again and is counted."""
    pytest.importorskip("distributed")
    lines = _validations(tmp_path, "dask")
    assert len(lines) == 2, lines
    assert len({line.split()[0] for line in lines}) == 2  # the harness and the Dask worker


def test_serial_run_hands_its_objects_to_the_harness(pybullet, tmp_path):
    """In-process (serial), the outcome holds the very record and results the run produced: no
    record -> JSON -> record, no results re-read from the store."""
    from demxval.adapters.base import RunRecord
    from demxval.backends import SerialBackend
    from demxval.matrix import _read_run, _task
    from demxval.runner import prepare
    from demxval.scenarios import load_scenario
    from demxval.store import RunStore

    prep = prepare(load_scenario("pair-elastic"), "pybullet")
    rs = RunStore(tmp_path / "store")
    with SerialBackend() as be:
        res = be.submit(_task(prep, rs, 120, 1, {})).result()
    assert isinstance(res["record"], RunRecord) and res["results"] is not None
    out = _read_run(prep, rs, res)
    assert out.ok and out.record is res["record"] and out.results is res["results"]
