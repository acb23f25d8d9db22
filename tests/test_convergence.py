"""dt_convergence: a run is told converged only against a real finer run (or a Richardson triple),
whatever the size of its timestep (issue 18: ``np.isclose``'s default atol = 1e-8 made every run
below ~2e-8 s its own half-step, "converged" with a change of 0)."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from demxval.metrics.convergence import dt_convergence


def test_a_lone_small_dt_is_not_its_own_half_step():
    # the case: T3 at T_c/1000, dt = 1.2e-8 s, no run at dt/2
    row = dt_convergence([1.2e-8], [0.95], tolerance=5e-3)[0]
    assert row["converged"] is None and row["how"] == "unknown" and row["against"] == ()


def test_two_small_dts_compare_the_coarse_with_the_fine_one():
    rows = {r["dt"]: r for r in dt_convergence([1.2e-8, 6e-9], [1.0, 1.1], tolerance=5e-3)}
    assert rows[1.2e-8]["converged"] is False and rows[1.2e-8]["against"] == (6e-9,)
    assert rows[1.2e-8]["error_estimate"] == pytest.approx(0.1 / 1.1)
    assert rows[6e-9]["converged"] is None  # the finest of two: nothing finer, no triple


def test_same_dt_is_relative():
    from demxval.metrics.convergence import same_dt

    assert same_dt(1e-12, 1e-12 * (1 + 1e-9)) and not same_dt(1e-12, 0.5e-12) and not same_dt(1e-9, 0.0)


#: timesteps from 1e-12 s to 1e-2 s, as the format allows (every SI value of magnitude 1e-30 .. 1e30)
DT = st.floats(min_value=1e-12, max_value=1e-2, allow_nan=False, allow_infinity=False)
SERIES = st.lists(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False), min_size=1, max_size=5)


def _series(dt0: float, ratio: int, offsets: list[float]):
    """A refinement series from dt0 by ``ratio`` and values 1 + offset (some repeated: a converged metric)."""
    dts = [dt0 / ratio**i for i in range(len(offsets))]
    return dts, [1.0 + 0.1 * o for o in offsets]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(dt0=DT, ratio=st.sampled_from([2, 3]), offsets=SERIES, tol=st.sampled_from([1e-3, 5e-3, 2e-2]))
def test_a_run_is_never_its_own_finer_run(dt0, ratio, offsets, tol):
    from demxval.metrics.convergence import same_dt

    dts, vals = _series(dt0, ratio, offsets)
    for d, row in zip(dts, dt_convergence(dts, vals, tol, ratio=ratio)):
        assert all(not same_dt(d, other) for other in row["against"])
        assert all(other in dts for other in row["against"])
        if row["how"].startswith("dt/"):
            assert row["against"][0] == pytest.approx(d / ratio, rel=1e-9)
        if d == min(dts) and len(dts) < 3:  # nothing finer and no triple: unknown, never converged
            assert row["converged"] is None


@settings(max_examples=300, deadline=None, derandomize=True)
@given(dt0=DT, ratio=st.sampled_from([2, 3]), offsets=SERIES, tol=st.sampled_from([1e-3, 5e-3, 2e-2]),
       scale=st.floats(min_value=1e-6, max_value=1e6, allow_nan=False))
def test_the_answer_does_not_depend_on_the_size_of_dt(dt0, ratio, offsets, tol, scale):
    dts, vals = _series(dt0, ratio, offsets)
    a = dt_convergence(dts, vals, tol, ratio=ratio)
    b = dt_convergence([d * scale for d in dts], vals, tol, ratio=ratio)
    for ra, rb in zip(a, b):
        assert (ra["converged"], ra["how"], len(ra["against"])) == (rb["converged"], rb["how"], len(rb["against"]))
        assert (math.isnan(ra["error_estimate"]) and math.isnan(rb["error_estimate"])) or \
            ra["error_estimate"] == pytest.approx(rb["error_estimate"], rel=1e-9, abs=1e-15)
