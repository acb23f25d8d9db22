"""Every failure of loading is a ScenarioError (issue 13, item 8): the reproductions, then the fuzz.

The fuzz (tests/fuzz_scenarios.py) runs in worker processes, one per core (at most 2), each under
a memory limit and a wall-clock limit, each case under its own time limit; 10 000 cases by default
(DEMXVAL_FUZZ_CASES for a longer local run; ``pytest -s`` prints the outcomes by kind).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from demxval.scenarios import ScenarioError, library_path, load_scenario, scenario_from_dict, scenario_from_text

HERE = Path(__file__).parent
#: address space of a fuzz worker: a runaway allocation is a MemoryError, counted as a failure
MEMORY_LIMIT = 3 * 2**30
#: peak resident memory a worker may reach (it starts at ~120 MB)
PEAK_RSS_MB = 1024


def base(name: str = "pair-elastic") -> dict:
    return tomllib.loads(library_path(name).read_text())


def only_scenario_error(fn) -> ScenarioError:
    with pytest.raises(ScenarioError) as err:
        fn()
    assert not any(p.startswith("(scenario): internal error") for p in err.value.problems), err.value
    return err.value


# ----------------------------------------------------------------------------- the reproductions
@pytest.mark.parametrize("mutate", [
    lambda d: d["particle_sets"][0].update(radii=[]),                      # IndexError in pre-validation
    lambda d: d["domain"].pop("lo"),                                       # KeyError
    lambda d: d.update(walls=[{"point": [0, 0, 0]}]),                      # KeyError: normal
    lambda d: d.update(walls=[{"name": "w", "point": 1, "normal": [0, 1, 0], "material": "glass"}]),  # TypeError
    lambda d: d["walls"][0].update(normal=[0, 0]),                         # IndexError
    lambda d: d.update(particles=[{"radius": "1 mm"}]),                    # KeyError: position
    lambda d: d.update(particles=5),                                       # TypeError
    lambda d: d.update(domain=[1, 2]),                                     # TypeError
    lambda d: d["domain"].update(lo=[10**400, 0, 0]),                      # OverflowError in units.py
    lambda d: d["particle_sets"][0].update(region={"lo": [0, 0, 0], "hi": [1e-3, 1e-3]}),
    lambda d: d.update(packing=5),
    lambda d: d.update(sources=[{"x": float("nan")}]),
])
def test_generation_and_resolution_errors_are_scenario_errors(mutate):
    data = base("oedo-smoke-55kpa")
    mutate(data)
    only_scenario_error(lambda: scenario_from_dict(data, "test", library_path("oedo-smoke-55kpa").parent))


@pytest.mark.parametrize("mutate", [
    lambda d: d["materials"][0].update(youngs_modulus=1e300),             # ZeroDivisionError in physics.py
    lambda d: d["run"].update(duration=1e300),                            # OverflowError (steps)
    lambda d: d["timestep"].update(impact_velocity="1e200 m/s"),          # OverflowError (v ** 2)
    lambda d: d["particles"][0].update(radius=1e-300),
    lambda d: d["particles"][0].update(velocity=[1e300, 0, 0]),
    lambda d: d["timestep"].update(fraction=1e-300),
])
def test_arithmetic_out_of_range_is_a_scenario_error(mutate):
    data = base()
    mutate(data)
    only_scenario_error(lambda: scenario_from_dict(data))


def test_not_a_file_not_text_not_a_table(tmp_path):
    (tmp_path / "folder.toml").mkdir()
    assert "is a folder" in str(only_scenario_error(lambda: load_scenario(tmp_path / "folder.toml")))
    (tmp_path / "latin1.toml").write_bytes(b'[meta]\nname = "caf\xe9"\n')
    assert "not UTF-8" in str(only_scenario_error(lambda: load_scenario(tmp_path / "latin1.toml")))
    only_scenario_error(lambda: scenario_from_dict([1, 2]))  # not a table
    only_scenario_error(lambda: scenario_from_text("x = [" * 100_000))  # nested too deeply for tomllib


def test_a_same_named_folder_does_not_crash_a_library_load(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pair-elastic").mkdir()
    assert load_scenario("pair-elastic").meta.name == "pair-elastic"


# ----------------------------------------------------------------------------- the fuzz
def _limits():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def test_fuzz_the_loader_raises_only_scenario_errors():
    cases = int(os.environ.get("DEMXVAL_FUZZ_CASES", 10_000))
    workers = max(1, min(2, os.cpu_count() or 1))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "DEMXVAL_FUZZ_CASES": str(cases)}
    budget = 120 + 0.05 * cases / workers  # 10 000 cases on 2 cores: ~40 s measured, 370 s allowed
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, str(HERE / "fuzz_scenarios.py"), str(k), str(workers)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_limits)
             for k in range(workers)]
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=max(1.0, budget - (time.perf_counter() - t0)))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail(f"the fuzz did not finish within {budget:.0f} s (a case hung in C code?)")
        assert out.strip(), f"fuzz worker died (exit {p.returncode}):\n{err[-3000:]}"
        outs.append(json.loads(out))
    summary = _merge(outs, time.perf_counter() - t0)
    print("\nfuzz summary:", json.dumps(summary, indent=1))
    assert summary["cases"] >= cases
    assert summary["failed"] == 0, json.dumps(summary["failures"], indent=1)
    assert summary["peak_rss_mb"] < PEAK_RSS_MB


def _merge(outs: list[dict], wall: float) -> dict:
    outcomes: dict[str, int] = {}
    for o in outs:
        for k, n in o["outcomes"].items():
            outcomes[k] = outcomes.get(k, 0) + n
    by_kind: dict[str, int] = {}
    for k, n in outcomes.items():
        kind = k.split(" ", 1)[1].split(":")[0]
        by_kind[kind] = by_kind.get(kind, 0) + n
    return {"cases": sum(o["cases"] for o in outs), "workers": len(outs), "wall_s": round(wall, 1),
            "seeds": [o["seed"] for o in outs], "failed": sum(o["failed"] for o in outs),
            "slowest_case_s": max(o["slowest_case_s"] for o in outs),
            "peak_rss_mb": max(o["peak_rss_mb"] for o in outs), "by_kind": by_kind,
            "outcomes": dict(sorted(outcomes.items())), "failures": [f for o in outs for f in o["failures"]]}
