"""The cost model: startup and rate per engine calibrated on the store's past runs of a similar
size, the fraction of steps of scenes whose stages end early, the shipped figures as fallback."""

from __future__ import annotations

import pytest
from runs_helpers import pair_cells

from demxval.adapters import get_adapter
from demxval.cost import CostModel, PastRun, RunSpec, estimate, format_estimate, past_runs
from demxval.matrix import run_matrix


def pair(wall: float, engine: str = "liggghts") -> PastRun:
    return PastRun(engine, 2, 500, 500, 1, "run", wall)


def packing(wall: float, steps_run: int, particles: int = 900, stage: str = "packing", engine: str = "liggghts"):
    return PastRun(engine, particles, 400_000, steps_run, 1, stage, wall, ends_early=True)


def test_without_history_the_shipped_figures_and_an_upper_bound_on_steps():
    model = CostModel()
    c = model.cost(RunSpec("lammps", 900, 400_000, ends_early=True))
    assert c.startup == get_adapter("lammps").cost.startup and c.rate == get_adapter("lammps").cost.rate and c.steps == 400_000
    assert c.seconds == pytest.approx(get_adapter("lammps").cost.startup + 900 * 400_000 / get_adapter("lammps").cost.rate)
    assert "steps at most (stages may end early)" in c.sources


def test_calibrated_on_past_runs_of_a_similar_size():
    # startup from the small runs; rate from the 900-bead runs only; steps from runs of the same stage
    history = [pair(0.3), pair(0.4), pair(0.5), packing(10.4, 80_000), packing(8.4, 60_000),
               packing(100.0, 80_000, particles=4100), packing(5.0, 400_000, stage="moduli")]
    model = CostModel(history)
    c = model.cost(RunSpec("liggghts", 800, 400_000, stage="packing", ends_early=True))
    assert c.startup == pytest.approx(0.4)
    rate = (900 * 80_000 / 10.0 + 900 * 60_000 / 8.0) / 2  # the packing runs' (a moduli stage costs otherwise)
    assert c.rate == pytest.approx(rate)
    assert c.steps == pytest.approx(400_000 * 0.175)  # median of 0.2 and 0.15: packings, not moduli
    assert c.seconds == pytest.approx(0.4 + 800 * 400_000 * 0.175 / rate)
    assert model.rate("liggghts", 900, stage="moduli")[0] == pytest.approx(900 * 400_000 / 4.6)
    assert model.rate("liggghts", 900, stage="sweep")[0] == pytest.approx(900 * 80_000 / 10.0)  # no such: all 3
    # another engine, or another size, has no such runs: shipped figures (the steps fraction is the scene's)
    other = model.cost(RunSpec("lammps", 800, 400_000, stage="packing", ends_early=True))
    assert other.rate == get_adapter("lammps").cost.rate and other.steps == pytest.approx(400_000 * 0.175)
    assert model.cost(RunSpec("liggghts", 20_000, 1000)).rate == get_adapter("liggghts").cost.rate


def test_the_fraction_of_steps_comes_from_runs_of_a_similar_planned_length():
    """Issue 18: the default report's invariance packings (386k steps planned, ~15 % run) were estimated at the
    fraction of the stability map's 5k-step packings (which run to the end) and the reverse: 3.3x high on the
    one, 0.6x on the other (bench/cost_by_part.py on a default-report store)."""
    def probe(steps):  # a stability map's short packing: runs all its steps
        return PastRun("liggghts", 200, steps, steps, 1, "packing", 2.0, ends_early=True)

    history = [probe(5392), probe(10783), probe(21564), packing(10.0, 60_000, particles=200)]
    model = CostModel(history)
    long = model.cost(RunSpec("liggghts", 200, 400_000, stage="packing", ends_early=True))
    short = model.cost(RunSpec("liggghts", 200, 10_000, stage="packing", ends_early=True))
    assert long.steps == pytest.approx(60_000) and short.steps == pytest.approx(10_000)
    # no run of a similar length: the upper bound, not another length's fraction
    assert model.cost(RunSpec("liggghts", 200, 100_000_000, stage="packing", ends_early=True)).steps == 100_000_000


def test_the_estimate_table_says_where_its_figures_come_from():
    model = CostModel([pair(0.3), pair(0.4), pair(0.5)])
    est = estimate([RunSpec("liggghts", 2, 500)] * 4 + [RunSpec("yade", 200, 1000)], slots=2, model=model)
    assert est.per_engine["liggghts"]["seconds"] == pytest.approx(4 * (0.4 + 1000 / get_adapter("liggghts").cost.rate))
    text = format_estimate(est)
    assert "startup of 3 small runs" in text and "shipped startup" in text and "shipped rate" in text


@pytest.mark.liggghts
def test_a_committed_run_tells_the_model_its_size_and_steps(liggghts, tmp_path):
    store = tmp_path / "store"
    outs = run_matrix(pair_cells(2), store, 60, backend="serial", quiet=True)
    runs = past_runs(store)
    assert sorted((r.particles, r.planned_steps, r.steps_run) for r in runs) == \
        sorted((len(o.scenario.particles), o.scenario.n_steps, o.scenario.n_steps) for o in outs)
    assert sorted(r.wall for r in runs) == sorted(o.record.wall_time for o in outs)
    s0, source = CostModel.from_store(store).startup("liggghts")
    assert source == "startup of 4 small runs" and min(r.wall for r in runs) <= s0 <= max(r.wall for r in runs)
