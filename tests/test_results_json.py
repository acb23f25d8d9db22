"""One strict writer for every results.json (reports/results_json.py): a missing value is null, never NaN."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from runs_helpers import strict_json

from demxval.reports.results_json import dumps, write_results
from demxval.scenarios import load_scenario
from demxval.scenarios.transforms import at_fraction
from demxval.status import Status


def test_missing_and_non_finite_values_are_null_and_numpy_is_plain():
    payload = {"t": [math.nan, math.inf, -math.inf, np.float32("nan"), pd.NA, pd.NaT, None],
               "n": [np.int64(3), np.float64(0.1), np.bool_(True), np.array([1.5, np.nan]), 2j],
               "status": Status.BLEW_UP, (1, 2): "tuple key"}
    data = strict_json_text(dumps(payload))
    assert data["t"] == [None] * 7
    assert data["n"] == [3, 0.1, True, [1.5, None], [0.0, 2.0]] and type(data["n"][0]) is int
    assert data["status"] == "blew up" and data["(1, 2)"] == "tuple key"


def test_a_table_round_trips_its_numbers_exactly():
    df = pd.DataFrame({"x": [1 / 3, 6.02214076e23, np.nan], "engine": ["yade", "lammps", "liggghts"]})
    back = strict_json_text(dumps({"rows": df.to_dict("records")}))["rows"]
    assert [r["x"] for r in back] == [1 / 3, 6.02214076e23, None]


def test_the_strict_parser_refuses_what_json_dumps_writes_for_nan(tmp_path):
    import json

    (tmp_path / "results.json").write_text(json.dumps({"miss": math.nan}))
    with pytest.raises(ValueError, match="NaN is not JSON"):
        strict_json(tmp_path / "results.json")
    write_results(tmp_path / "results.json", {"miss": math.nan})
    assert strict_json(tmp_path / "results.json") == {"miss": None}


def strict_json_text(text: str):
    import json

    def refuse(word):
        raise ValueError(f"{word} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.liggghts
def test_the_pair_and_invariance_reports_of_real_runs_are_strict_json(liggghts, tmp_path):
    """Real LIGGGHTS runs (two timesteps of the elastic pair: a series, with metrics that have no value),
    the pair report and the invariance report of them: every written results.json parses strictly, and the
    values NaN stood for are null."""
    from demxval.reports.invariance import write_invariance_report
    from demxval.reports.pairs import write_pair_report
    from demxval.runner import run_scenario
    from demxval.studies.invariance import CHECKS, Twin, result
    from demxval.studies.pairs import result as pairs_result

    store = tmp_path / "store"
    outs = [run_scenario(at_fraction(load_scenario("pair-elastic"), f), "liggghts", store) for f in (1 / 25, 1 / 50)]
    assert all(o.ok for o in outs)
    write_pair_report(pairs_result(outs, ["liggghts", "yade"]), tmp_path / "pairs")
    pairs = strict_json(tmp_path / "pairs" / "results.json")
    assert pairs["runs"] and any(v is None for r in pairs["metrics"] for v in r.values())
    write_invariance_report(result([Twin(CHECKS[0], "contact", outs[0], outs[0])], ["liggghts"]), tmp_path / "inv")
    inv = strict_json(tmp_path / "inv" / "results.json")
    assert inv["checks"] and {r["verdict"] for r in inv["checks"]} == {"pass"}
