"""Health checks on real runs: every case of a blown-up, stalled, soft or restless run gets its status or flag."""

from __future__ import annotations

import importlib.util
import time

import pytest

from demxval.adapters import get_adapter
from demxval.metrics.health import check_health
from demxval.reports.tolerances import HEALTH_BOUNDS
from demxval.runner import run_scenario
from demxval.scenarios import load_scenario
from demxval.scenarios.extremes import PairSpec, at_rayleigh, packing_member, pair_scene, speed_for_overlap

ENGINES = ["liggghts", "lammps", "yade", "pybullet"]
DEM_ENGINES = ["liggghts", "lammps", "yade"]


def issue_impact(fraction: float):
    """The library's elastic pair closing at 53 m/s (peak overlap ~5 % of R), dt = fraction x T_R."""
    sc = load_scenario("pair-elastic")
    parts = [p.model_dump(mode="json") for p in sc.particles]
    parts[0]["velocity"], parts[1]["velocity"] = [26.5, 0.0, 0.0], [-26.5, 0.0, 0.0]
    return at_rayleigh(sc.with_changes(particles=parts), fraction)


def fast_pair(fraction: float):
    """A pair at the high-speed family's 5 % overlap, dt = fraction x T_R."""
    return pair_scene(PairSpec("pair-fast", speed=speed_for_overlap(0.05)), fraction)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_step_of_ten_rayleigh_times_blows_up_on_every_engine(engine, request, tmp_path):
    request.getfixturevalue(engine)
    o = run_scenario(issue_impact(10.0), engine, tmp_path)
    assert o.record.status == "blew up" and o.results is None, (o.record.status, o.record.message)
    assert "step" in o.record.message
    if engine in ("liggghts", "lammps"):
        assert "Lost atoms" in o.record.message and "at step 2" in o.record.message
    else:  # the first recorded step carries the beads half a radius into each other
        assert "overlap" in o.record.message and "step 1" in o.record.message


@pytest.mark.parametrize("engine", DEM_ENGINES)
def test_energy_growth_without_input_is_a_blow_up(engine, request, tmp_path):
    request.getfixturevalue(engine)
    o = run_scenario(fast_pair(1.5), engine, tmp_path)
    assert o.record.status == "blew up" and "total energy grew by a factor" in o.record.message, o.record.message


@pytest.mark.parametrize("engine", ENGINES)
def test_a_resolved_fast_impact_stays_ok_with_the_engine_loop_timed(engine, request, tmp_path):
    request.getfixturevalue(engine)
    o = run_scenario(fast_pair(0.25), engine, tmp_path)
    assert o.ok, o.record.message
    assert all("small-strain" in f for f in o.record.flags) and len(o.record.flags) == 1  # 5 % of R > 2 %
    assert 0 < o.record.loop_time < o.record.wall_time and o.results.meta["startup_time"] > 0
    assert o.results.meta["health"]["checked"] == ["engine events", "non-finite", "out of bounds", "overlap",
                                                   "energy growth"]


@pytest.mark.parametrize("engine", ENGINES)
def test_a_soft_pair_is_flagged_outside_hertz_small_strain(engine, request, tmp_path):
    request.getfixturevalue(engine)
    o = run_scenario(pair_scene(PairSpec("pair-soft", youngs_modulus=1e5), 0.25), engine, tmp_path)
    assert o.ok, o.record.message
    [flag] = o.record.flags
    assert "beyond Hertz's small-strain range" in flag
    overlap = float(flag.split("overlap up to ")[1].split()[0])
    assert 0.09 < overlap < 0.14  # 12 % of R with Hertz-Mindlin, 10 % with pybullet's linear spring


@pytest.mark.slow
@pytest.mark.parametrize("engine", DEM_ENGINES)
def test_a_packing_at_five_rayleigh_times_blows_up_without_hanging(engine, request, tmp_path):
    request.getfixturevalue(engine)
    t0 = time.perf_counter()
    o = run_scenario(at_rayleigh(packing_member("oedo-smoke-55kpa-s1"), 5.0), engine, tmp_path, stage="packing",
                     timeout=300)
    assert o.record.status == "blew up", (o.record.status, o.record.message)
    assert time.perf_counter() - t0 < 60  # YADE's watchdog: particles out of the box, not the timeout
    if engine == "yade":
        assert "left the domain" in o.record.message and "at step" in o.record.message
    else:
        assert "Lost atoms" in o.record.message and "between step 0 and step 451" in o.record.message


@pytest.mark.slow
def test_a_stiff_packing_stopped_by_the_glass_rule_is_flagged_not_at_rest(liggghts, tmp_path):
    sc = packing_member("oedo-smoke-55kpa-s1-e1e12", youngs_modulus=1e12)
    o = run_scenario(sc, "liggghts", tmp_path, stage="packing")
    assert o.ok and o.results.meta["stages"][-1]["ended_by"] == "until"
    [flag] = [f for f in o.record.flags if "not at rest" in f]
    assert float(flag.split("kinetic / elastic energy ")[1].split()[0]) > 1.0


def test_a_glass_packing_at_rest_is_not_flagged(liggghts, tmp_path):
    o = run_scenario(packing_member("oedo-smoke-55kpa-s1"), "liggghts", tmp_path, stage="packing")
    assert o.ok and not [f for f in o.record.flags if "not at rest" in f]


def test_a_blown_up_run_is_kept_and_not_rerun(liggghts, tmp_path):
    first = run_scenario(issue_impact(10.0), "liggghts", tmp_path)
    again = run_scenario(issue_impact(10.0), "liggghts", tmp_path)
    assert first.record.status == again.record.status == "blew up" and not first.reused and again.reused
    assert again.record.message == first.record.message


def test_reused_blow_ups_count_as_reused_failures_never_as_negative_new_runs(liggghts, tmp_path):
    """Issue 18: a part whose reused runs include blown-up ones read "1 ok (7 reused from the store, -6 new),
    6 failed". One run that blows up and one that does not, on LIGGGHTS, then the same matrix again."""
    import io

    from demxval.matrix import Cell, run_matrix

    cells = [Cell(issue_impact(10.0), "liggghts"), Cell(issue_impact(0.1), "liggghts")]
    first = run_matrix(cells, tmp_path, 120, backend="serial", stream=io.StringIO())
    assert [o.record.status for o in first] == ["blew up", "ok"]
    log = io.StringIO()
    again = run_matrix(cells, tmp_path, 120, backend="serial", stream=log)
    assert all(o.reused for o in again)
    summary = log.getvalue().strip().splitlines()[-1]
    assert summary.startswith("2/2 runs: 1 ok (1 reused from the store, 0 new), 1 failed (1 reused from the store)"), \
        summary


def test_the_runner_budget_cuts_a_stalled_run_with_the_step_it_reached(yade, tmp_path):
    o = run_scenario(packing_member("oedo-smoke-55kpa-s1"), "yade", tmp_path, stage="packing", timeout=6.0)
    assert o.record.status == "timeout" and "stalled: over the wall-clock budget of 4.8 s at step" in o.record.message
    assert int(o.record.message.rsplit("at step ", 1)[1]) > 0  # the runner stopped itself and said how far it got


def test_engine_log_events_read_what_liggghts_said(liggghts, tmp_path):
    o = run_scenario(issue_impact(10.0), "liggghts", tmp_path)
    events = get_adapter("liggghts").log_events(issue_impact(10.0), o.folder)
    assert [e.kind for e in events if e.blow_up] == ["lost atoms"] and events[0].step == 2


def test_health_needs_its_bounds():
    with pytest.raises(ValueError, match="needs bounds energy_growth, overlap, small_strain, at_rest, network_at_rest"):
        check_health(issue_impact(0.25), None, (), {"overlap": 0.5})


def test_the_harness_bounds_are_the_stated_tolerances():
    assert HEALTH_BOUNDS == {"energy_growth": 0.25, "overlap": 0.5, "small_strain": 0.02, "at_rest": 1.0,
                             "network_at_rest": 1e-3}


def _stage_rules():
    from importlib import resources

    path = resources.files("demxval.adapters") / "engine_scripts" / "stage_rules.py"
    spec = importlib.util.spec_from_file_location("stage_rules", str(path))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_watchdog_stops_a_particle_outside_the_box_and_names_the_budget_variable():
    from demxval.adapters.staged import BUDGET_ENV

    rules = _stage_rules()
    assert rules.BUDGET_ENV == BUDGET_ENV
    dog = rules.Watchdog({"domain": {"lo": [0, 0, 0], "hi": [1, 1, 1], "periodic": [True, False, True]}})
    dog.check(100, lambda: [(5.0, 0.5, -3.0)])  # outside only along periodic axes: fine
    with pytest.raises(rules.Stopped, match="particle 1 left the domain along y") as stop:
        dog.check(200, lambda: [(0.5, 0.5, 0.5), (0.5, 1.5, 0.5)])
    assert stop.value.exit_code == rules.EXIT_BLEW_UP and stop.value.step == 200
