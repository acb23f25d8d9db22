"""Reading units: one SI prefix per column chosen from its values, the unit in every header; tables
scroll inside their box."""

from __future__ import annotations

import numpy as np
import pandas as pd

from demxval.reports import html
from demxval.reports.units import fmt_si, prefix_for, with_units


def test_a_prefix_puts_the_typical_value_between_1_and_1000():
    assert prefix_for([2.1127e8, 1.9e8], "Pa") == (1e6, "MPa")
    assert prefix_for([10e3, 55e3, 113e3], "Pa") == (1e3, "kPa")
    assert prefix_for([3.4e-6, np.nan, 0.0], "s") == (1e-6, "us")
    assert prefix_for([0.6, 0.62], "1") == (1.0, "1") and prefix_for([], "Pa") == (1.0, "Pa")
    assert fmt_si(2.1127e8, "Pa") == "211.3 MPa" and fmt_si(55000.0, "Pa") == "55 kPa" and fmt_si(0.95, "1") == "0.95"


def test_columns_are_scaled_and_headed_with_their_unit():
    df = pd.DataFrame({"stress": [10e3, 55e3, 113e3], "M": [1.2e8, 2.1e8, np.nan], "engine": list("abc"),
                       "phi": [0.6, 0.61, 0.62]})
    out = with_units(df, {"stress": "Pa", "M": "Pa", "phi": "1"})
    assert list(out.columns) == ["stress [kPa]", "M [MPa]", "engine", "phi [-]"]
    assert out["stress [kPa]"].tolist() == [10.0, 55.0, 113.0] and out["M [MPa]"].iloc[1] == 210.0
    assert np.isnan(out["M [MPa]"].iloc[2]) and df["stress"].iloc[0] == 10e3  # the input is left alone


def test_a_table_scrolls_inside_its_box_and_details_fold():
    page = html.table(pd.DataFrame({"a": [1.0]}), None)
    assert page.startswith("<div class='tbl'><table>") and ".tbl{max-width:100%;overflow-x:auto" in html.STYLE
    assert html.details("3 FAIL <x>", "<p>body</p>") == "<details><summary>3 FAIL &lt;x&gt;</summary><p>body</p></details>"
