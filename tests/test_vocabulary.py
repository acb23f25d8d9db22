"""The one status vocabulary (demxval.status) and the one verdict vocabulary (metrics.verdict)."""

import dataclasses
import json

import pytest

from demxval.adapters.base import RunRecord
from demxval.metrics.verdict import WORDS, Kind, css_class, kind_of, verdict
from demxval.reports import html, summary
from demxval.status import Status, status_of

# the words every existing run store holds in record.json: they must read back unchanged
STORED = ["ok", "not installed", "unsupported", "failed", "timeout", "unreadable", "blew up"]


def test_status_words_are_the_stored_ones():
    assert sorted(s.value for s in Status) == sorted(STORED)
    for word in STORED:
        rec = RunRecord("yade", word)
        assert rec.status is Status(word) and rec.status == word
        assert json.loads(json.dumps(rec.to_json()))["status"] == word


def test_final_and_failed():
    assert {s for s in Status if s.final} == {Status.OK, Status.BLEW_UP}
    assert {s for s in Status if s.failed} == {Status.FAILED, Status.TIMEOUT, Status.UNREADABLE, Status.BLEW_UP}
    assert {s for s in Status if not s.ran} == {Status.NOT_INSTALLED, Status.UNSUPPORTED}


def test_unknown_status_names_the_known_ones():
    with pytest.raises(ValueError, match="'exploded'.*known: ok"):
        status_of("exploded")


def test_every_status_is_a_verdict_word_of_its_kind():
    """A run that gave no result shows its status on the first screen: a failed one counts as FAIL."""
    for s in Status:
        assert s.value in WORDS
        want = Kind.PASS if s is Status.OK else Kind.FAIL if s.failed else Kind.NOT_JUDGED
        assert kind_of(s) is want, s


@pytest.mark.parametrize("word,kind,cls", [("unstable", Kind.FAIL, "fail"), ("bracketed", Kind.PASS, "pass"),
                                           ("converged", Kind.PASS, "pass"), ("agree, not converged",
                                                                              Kind.NOT_JUDGED, "approx")])
def test_words_the_old_tables_missed(word, kind, cls):
    assert kind_of(word) is kind and css_class(word) == cls
    assert f"class='{cls}'" in html.table(summary.rows_frame([{"verdict": word}]))


def test_verdict_is_frozen_and_reads_its_kind():
    v = verdict("disagree", "engine disagreement: 3 %")
    assert v.failed and not v.passed and str(v) == "disagree" and v.reason.startswith("engine")
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.word = "agree"
    assert verdict("some study's own word").kind is Kind.NOT_JUDGED


def test_first_screen_counts_by_kind():
    rows = summary.rows_frame([{"engine": "yade", "verdict": w} for w in ("stable", "unstable", "bracketed",
                                                                           "unreadable", "not installed")])
    c = summary.counts(rows).set_index("engine").loc["yade"]
    assert (c["pass"], c["FAIL"]) == (2, 2)


def test_judge_a_difference_against_a_tolerance():
    from demxval.metrics.verdict import Tolerance, judge

    tol = Tolerance("t", 1e-3, "a test", "why")
    assert judge(5e-4, tol).passed and judge(-1e-3, tol).passed
    miss = judge(2e-3, tol)
    assert miss.failed and "0.002" in miss.reason and "(t)" in miss.reason
    assert judge(float("nan"), tol).word == "info" and judge(float("nan"), tol, missing="FAIL").failed
    assert judge(1.0, None).kind is Kind.NOT_JUDGED
