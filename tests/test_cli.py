"""Command-line arguments are checked before anything runs (issue 13, item 11): a finite positive
--timeout, known engines (an empty --engines is an error, not "all"), a --scheduler that parses,
and a translate that names a bad engine or --out and never overwrites without --force."""

from __future__ import annotations

import subprocess
import sys

import pytest

from runs_helpers import strict_json

from demxval.cli import main


def usage_error(argv, capsys) -> str:
    """argparse's exit status 2 and its message."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "-inf", "soon"])
def test_timeout_must_be_finite_and_positive(value, capsys):
    assert "--timeout" in usage_error(["report", "--timeout", value], capsys)


@pytest.mark.parametrize("value, expected", [("", "no engine given"), (",", "unknown engine"),
                                             ("ligghts", "unknown engine(s) 'ligghts'"),
                                             ("liggghts,,yade", "unknown engine(s) ''")])
def test_engines_must_be_known_and_not_empty(value, expected, capsys):
    err = usage_error(["report", "--engines", value], capsys)
    assert expected in err and "liggghts, yade, lammps, pybullet" in err


@pytest.mark.parametrize("address", ["not an address", "tcp://", "tcp://host:99999", "http://host:8786",
                                     "tcp://host:8786 --x"])
def test_a_scheduler_that_does_not_parse_says_so(address, capsys):
    assert "is not a Dask scheduler address" in usage_error(["report", "--scheduler", address], capsys)


def test_what_held_valid_arguments_parse():
    from demxval.cli import build_parser

    args = build_parser().parse_args(["report", "--timeout", "30", "--engines", "yade,liggghts,yade",
                                      "--scheduler", "tcp://10.0.0.5:8786"])
    assert args.timeout == 30.0 and args.engines == "yade,liggghts" and args.scheduler == "tcp://10.0.0.5:8786"


def test_translate_an_unknown_engine_is_a_clear_error(tmp_path, capsys):
    err = usage_error(["translate", "pair-elastic", "--engine", "ligghts", "--out", str(tmp_path)], capsys)
    assert "invalid choice: 'ligghts'" in err and "liggghts" in err


def test_translate_into_a_file_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert main(["translate", "pair-elastic", "--engine", "liggghts", "--out", str(tmp_path / "afile")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert (tmp_path / "afile").read_text() == "x"


def test_translate_never_overwrites_without_force(tmp_path, capsys):
    (tmp_path / "README.md").write_text("my notes")
    assert main(["translate", "pair-elastic", "--engine", "liggghts", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "already holds README.md" in err and "--force" in err
    assert (tmp_path / "README.md").read_text() == "my notes" and not (tmp_path / "in.liggghts").exists()
    assert main(["translate", "pair-elastic", "--engine", "liggghts", "--out", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "in.liggghts").exists() and "pair-elastic for liggghts" in (tmp_path / "README.md").read_text()


def test_translate_an_unknown_variant_is_a_clear_error(tmp_path, capsys):
    assert main(["translate", "pair-elastic", "--engine", "liggghts", "--out", str(tmp_path / "o"),
                 "--variant", "nope"]) == 2
    assert "has no variant 'nope'" in capsys.readouterr().err and not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- report's exit status
def _study(name, scenes):
    """A study of real LIGGGHTS runs of ``scenes`` (callables making a scene), reported as pairs."""
    from demxval.matrix import Cell
    from demxval.studies import Study
    from demxval.studies.pairs import result, write

    return Study(name, lambda engines, run_cells, store: result(run_cells([Cell(s(), "liggghts") for s in scenes]),
                                                                 engines), write)


@pytest.mark.liggghts
@pytest.mark.parametrize("case", ["one run fails", "every run times out", "every run ok"])
def test_report_exits_1_when_a_run_failed_and_still_writes_the_report(liggghts, tmp_path, monkeypatch, capsys,
                                                                       case):
    """`demxval report` exits 1 (RUNS_FAILED) when any run failed, timed out, did not read back or blew up,
    and writes the report all the same; 0 when every run was ok (issue 13, item 11)."""
    import sys

    from runs_helpers import counting_engine, failing_scene

    import demxval.studies as studies
    from demxval.cli import RUNS_FAILED
    from demxval.scenarios import load_scenario
    from demxval.scenarios.transforms import at_fraction

    good = lambda: at_fraction(load_scenario("pair-elastic"), 1 / 25)  # noqa: E731
    scenes = {"one run fails": [good, failing_scene], "every run times out": [good, good],
              "every run ok": [good]}[case]
    counting_engine(tmp_path, liggghts.argv, monkeypatch)  # runs the failing scene starved of memory
    module = sys.modules[__name__]
    monkeypatch.setattr(module, "STUDY_UNDER_TEST", _study("under-test", scenes), raising=False)
    monkeypatch.setitem(studies.REGISTRY, "under-test", f"{__name__}:STUDY_UNDER_TEST")
    timeout = "0.001" if case == "every run times out" else "60"
    code = main(["report", "--suite", "under-test", "--engines", "liggghts", "--out", str(tmp_path / "out"),
                 "--store", str(tmp_path / "store"), "--timeout", timeout, "--backend", "serial"])
    err = capsys.readouterr().err
    runs = strict_json(tmp_path / "out" / "results.json")["runs"]
    assert (tmp_path / "out" / "report.html").is_file()
    if case == "every run ok":
        assert code == 0 and [r["status"] for r in runs] == ["ok"] and "failed (" not in err
    elif case == "one run fails":
        assert code == RUNS_FAILED == 1
        assert sorted(r["status"] for r in runs) == ["failed", "ok"]
        assert "demxval report: 1 of 2 run(s) failed (1 failed)" in err
    else:
        assert code == RUNS_FAILED and {r["status"] for r in runs} == {"timeout"}
        assert "demxval report: 1 of 1 run(s) failed (1 timeout)" in err  # the two cells are one run
def test_engines_all_is_every_engine_and_validate_checks_engines_alike(capsys):
    from demxval.adapters import ENGINES
    from demxval.cli import build_parser

    assert build_parser().parse_args(["run", "x.toml", "--engines", "all"]).engines == ",".join(ENGINES)
    assert ENGINES[:4] == ("liggghts", "yade", "lammps", "pybullet")  # the registry's order, new engines after
    assert "unknown engine(s) 'ligghts'" in usage_error(["validate", "pair-elastic", "--engines", "ligghts"], capsys)
    assert "--timeout" in usage_error(["run", "x.toml", "--timeout", "nan"], capsys)


def test_validate_takes_what_run_takes(tmp_path, monkeypatch, capsys):
    """Issue 18: `demxval validate` refused a folder that `demxval run` accepts. A folder (its *.toml), a glob,
    a library name and a family file, each checked; a folder with no scene says so and exits 1."""
    from pathlib import Path

    scenes = Path(__file__).parent / "scenes"
    folder = scenes / "run"
    files = sorted(folder.glob("*.toml"))
    assert main(["validate", str(folder), str(scenes / "rigid-*.toml"), "pair-elastic"]) == 0
    out = capsys.readouterr().out
    for f in [*files, scenes / "rigid-floor.toml"]:
        assert f"{f}: ok" in out, f
    assert "pair-elastic: ok" in out and "family 'floor-e'" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["validate", str(empty), str(tmp_path / "none-*.toml")]) == 1
    err = capsys.readouterr().err
    assert f"{empty}: no such file, folder with *.toml files" in err and "none-*.toml: no such file" in err


def test_validate_of_a_small_scene_imports_no_heavy_library():
    """`demxval validate` of a small scene stays instant (issue 17: ~1 s of its 2.4 s was imports): the
    libraries only a run or a report needs are not imported. A merge that put pandas back on this path
    (the cost figures living beside the adapters' result tables) is what this catches."""
    heavy = ("pandas", "scipy.special", "scipy.spatial", "pint", "matplotlib")
    code = ("import sys; from demxval.cli import main; rc = main(['validate', 'pair-elastic']); "
            f"print(sorted(m for m in {heavy!r} if m in sys.modules)); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout
