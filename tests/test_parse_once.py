"""The scenario is validated once and checked against the engine's capabilities once per run on the
serial and pool backends (in the harness: its workers and the adapter's translation trust the prepared
cell), and twice on Dask (a remote worker checks the key itself); a run's record and results reach the
harness without a detour through JSON on the serial backend."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

#: counts every validation of a whole Scenario and every capability check of one (``Adapter.check``,
#: patched when ``demxval.adapters.base`` is first imported), in whichever process (the harness and the pool
#: workers it starts inherit PYTHONPATH), one line each in $DEMXVAL_TEST_COUNT: "pid what"
SITECUSTOMIZE = textwrap.dedent("""
    import importlib.abc
    import importlib.machinery
    import os
    import sys

    from pydantic import BaseModel

    _path = os.environ["DEMXVAL_TEST_COUNT"]

    def _note(what):
        with open(_path, "a") as f:
            f.write(f"{os.getpid()} {what}\\n")

    def _counting(name):
        orig = getattr(BaseModel, name).__func__

        def wrapped(cls, *args, **kwargs):
            if cls.__name__ == "Scenario":
                _note(name)
            return orig(cls, *args, **kwargs)

        setattr(BaseModel, name, classmethod(wrapped))

    for _name in ("model_validate", "model_validate_json"):
        _counting(_name)

    class _CountChecks(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name != "demxval.adapters.base":
                return None
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            run = spec.loader.exec_module

            def exec_module(module):
                run(module)
                check = module.Adapter.check

                def counted(self, scenario):
                    _note("check")
                    return check(self, scenario)

                module.Adapter.check = counted

            spec.loader.exec_module = exec_module
            return spec

    sys.meta_path.insert(0, _CountChecks())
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


def _kinds(lines: list[str]) -> tuple[list[str], list[str]]:
    """The validation lines and the check lines of a count."""
    return [x for x in lines if not x.endswith(" check")], [x for x in lines if x.endswith(" check")]


@pytest.mark.parametrize("backend", ["serial", "pool"])
def test_scenario_validated_and_checked_once_per_run(pybullet, tmp_path, backend):
    validations, checks = _kinds(_validations(tmp_path, backend))
    assert len(validations) == 1, validations  # the harness's load_scenario; the worker trusts its prepared cell
    assert len(checks) == 1, checks  # the harness's prepare; translate and read-back trust it, as the key


def test_counter_sees_a_worker_that_validates_and_checks(pybullet, tmp_path):
    """The count is not blind to worker processes: a Dask worker (another process, untrusted)
    validates and checks the scene again and is counted."""
    pytest.importorskip("distributed")
    validations, checks = _kinds(_validations(tmp_path, "dask"))
    assert len(validations) == 2, validations
    assert len({line.split()[0] for line in validations}) == 2  # the harness and the Dask worker
    assert len(checks) == 2 and len({line.split()[0] for line in checks}) == 2, checks


def test_translate_checks_unless_told_the_scene_was_checked():
    """A direct translate still refuses a scene the engine cannot run; ``checked=True`` (a prepared
    run's) skips the check, and builds the same job."""
    from demxval.adapters import get_adapter
    from demxval.adapters.base import UnsupportedFeatures
    from demxval.scenarios import load_scenario

    adapter = get_adapter("pybullet")
    sc = load_scenario("pair-elastic")
    periodic = sc.with_changes(domain={**sc.domain.model_dump(mode="json"), "periodic": [True, False, True]})
    with pytest.raises(UnsupportedFeatures):
        adapter.translate(periodic)
    assert adapter.translate(sc, checked=True).files == adapter.translate(sc).files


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
