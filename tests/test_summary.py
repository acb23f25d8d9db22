"""The first screen every report shares: per-engine counts, one line per failing group with its metric,
miss and reason; and the pair report's agreement counted only where both engines are converged in dt."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from demxval.reports import summary
from demxval.reports.pairs import agreement, analyse
from demxval.reports.summary import counts, failing_lines, first_screen, reason_for
from demxval.runner import run_scenario
from demxval.scenarios import load_scenario

ROWS = [
    {"engine": "yade", "group": "pair-elastic", "metric": "max_overlap", "verdict": "pass", "miss": 1e-5,
     "tolerance": 1e-3, "reason": ""},
    {"engine": "pybullet", "group": "pair-elastic", "metric": "max_overlap", "verdict": "FAIL", "miss": 0.03,
     "tolerance": 1e-3, "reason": reason_for("FAIL", approximated="hertz normal contact")},
    {"engine": "pybullet", "group": "pair-elastic", "metric": "contact_duration", "verdict": "FAIL", "miss": -0.2,
     "tolerance": 1e-3, "reason": reason_for("FAIL", approximated="hertz normal contact")},
    {"engine": "lammps", "group": "pair-damped", "metric": "normal_restitution", "verdict": "FAIL", "miss": 0.1,
     "tolerance": 5e-3, "reason": reason_for("FAIL", variant="native_damping")},
    {"engine": "lammps", "group": "pair-damped", "metric": "normal_restitution", "verdict": "agree, not converged",
     "miss": 1e-16, "tolerance": 1e-6, "reason": reason_for("agree, not converged", why="dt/2 0.21")},
    {"engine": "", "group": "paper", "metric": "M", "verdict": "info"},
]


def test_counts_per_engine_say_where_the_fails_come_from():
    c = counts(ROWS).set_index("engine")
    assert c.loc["pybullet", "FAIL"] == 2 and c.loc["pybullet", "pass"] == 0
    assert c.loc["pybullet", "FAILs come from"] == "2 approximated feature"
    assert c.loc["lammps", "FAILs come from"] == "1 adapter variant native_damping"
    assert c.loc["lammps", "not judged"] == "1 agree, not converged" and c.loc["(all)", "not judged"] == "1 info"
    assert c.loc["yade", "pass"] == 1 and c.loc["yade", "FAILs come from"] == ""


def test_one_line_per_failing_group_names_its_largest_miss():
    lines = failing_lines(ROWS)
    assert list(zip(lines["engine"], lines["group"])) == [("lammps", "pair-damped"), ("pybullet", "pair-elastic")]
    py = lines[lines["engine"] == "pybullet"].iloc[0]
    assert py["metric"] == "contact_duration" and py["miss"] == -0.2 and py["failing"] == 2
    page = first_screen(pd.DataFrame(ROWS), note="<p>n</p>")
    assert "<code>contact_duration</code> off by -0.2 (tolerance 0.001), 2 failing rows &mdash; approximated " \
           "feature: hertz normal contact" in page and page.endswith("<p>n</p></div>")


def test_reasons_most_specific_first_and_empty_input():
    assert reason_for("FAIL", approximated="x", variant="v").startswith("adapter variant v")
    assert reason_for("no reference", why="gross sliding only") == "reference outside its domain: gross sliding only"
    assert reason_for("disagree") == "engine disagreement" and reason_for("too coarse").startswith("timestep")
    assert reason_for("pass") == "" and "Nothing was judged" in first_screen([])
    frame = summary.rows_frame([{"engine": "a", "verdict": "pass"}])
    assert list(frame.columns) == list(summary.COLUMNS) and math.isnan(frame["miss"].iloc[0])
    assert "No failing group" in first_screen(frame)


def test_an_engine_with_many_failing_groups_shows_its_largest_misses_and_folds_the_rest():
    rows = [{"engine": "pybullet", "group": f"scene-{i}", "metric": "max_overlap", "verdict": "FAIL", "miss": 0.01 * i,
             "tolerance": 1e-3, "reason": "approximated feature: hertz"} for i in range(1, 6)]
    page = first_screen(rows)
    shown, folded = page.split("<details>")
    assert shown.count("<li>") == summary.SHOWN_PER_ENGINE and "scene-5" in shown and "scene-1" not in shown
    assert "2 more failing groups of pybullet" in folded and "scene-1" in folded


def test_a_miss_against_theory_ranks_before_a_difference_between_engines():
    """Issue 18: the first screen's top lines were force-history differences ("off by 1.6, tolerance 1e-06"),
    a million tolerances, above the miss against theory that the reader looks for first."""
    vs = {"quantity": "force_history", "against": "liggghts"}
    rows = [{"engine": "yade", "group": "pair-damped", "metric": summary.versus(vs), "verdict": "FAIL", "miss": 1.6,
             "tolerance": 1e-6, "reason": "engine disagreement"},
            {"engine": "yade", "group": "pair-damped", "metric": "normal_restitution", "verdict": "FAIL", "miss": 0.02,
             "tolerance": 5e-3, "reason": ""}]
    rows += [{**rows[0], "group": f"scene-{i}"} for i in range(4)]
    rows += [{**rows[1], "group": "pair-elastic", "miss": 0.006}]
    lines = failing_lines(rows)
    assert list(lines["metric"][:2]) == ["normal_restitution", "normal_restitution"]
    assert list(lines["group"][:2]) == ["pair-damped", "pair-elastic"]  # theory first, the larger miss on top
    assert lines.iloc[0]["failing"] == 2 and set(lines["metric"][2:]) == {"force_history vs liggghts"}
    shown = first_screen(rows).split("<details>")[0]
    assert shown.count("normal_restitution") == 2 and shown.count("force_history") == 1
    assert not summary.between_engines("normal_restitution") and summary.between_engines(lines["metric"].iloc[-1])


def _at(steps_per_contact: float):
    sc = load_scenario("pair-elastic")
    return sc.with_changes(timestep={"fraction": 1.0 / steps_per_contact, "of": "hertz", "stability_study": True})


@pytest.mark.liggghts
@pytest.mark.lammps
@pytest.mark.yade
def test_engines_that_agree_at_1_7_steps_per_contact_are_not_converged(liggghts, lammps, yade, tmp_path):
    """The issue's case: an elastic pair at 1.7 steps per contact loses a quarter of its energy on all three
    exact engines, which agree to round-off; with the same scene at dt/2 beside it that agreement reads
    "agree, not converged" (the restitution moves by far more than its tolerance from dt to dt/2)."""
    outcomes = [run_scenario(_at(n), e, tmp_path / "store") for n in (1.7, 3.4)
                for e in ("liggghts", "lammps", "yade")]
    assert all(o.ok for o in outcomes), [(o.engine, o.record.status, o.record.message) for o in outcomes]
    runs, metrics, extra = analyse(outcomes)
    agree = agreement(outcomes, metrics, extra["curves"])
    coarse = agree[(agree["quantity"] == "normal_restitution") & (agree["dt"] == agree["dt"].max())]
    e = metrics[(metrics["metric"] == "normal_restitution") & (metrics["dt"] == metrics["dt"].max())]["value"]
    assert e.max() < 0.9 and len(coarse) == 2, (e, coarse)  # a quarter of the energy gone, two engines vs the third
    assert (coarse["rel_difference"].abs() <= 1e-6).all()  # they agree to round-off ...
    assert set(coarse["verdict"]) == {"agree, not converged"}, coarse  # ... and that is not physics
    assert (coarse["dt_error_estimate"] > coarse["dt_tolerance"]).all() and not coarse["converged"].any()
    assert coarse["converged_how"].str.contains("dt/2").all()
