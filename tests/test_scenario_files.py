"""Files a scenario names (issue 13, items 5 and 6): packing files only inside the scenario's folder,
regular and bounded, with errors that do not tell what exists outside; library scenes always from
the library, and the command line saying when a bare name was a local file."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib

import pytest

from demxval.scenarios import ScenarioError, library_path, load_scenario, scenario_from_dict
from demxval.scenarios.files import read_bounded
from demxval.scenarios.packing import read_packing, write_packing

SCENE = "oedo-smoke-55kpa"
OUTSIDE = "must name a file inside the scenario's folder"


def packed_scene() -> dict:
    data = tomllib.loads(library_path(SCENE).read_text())
    data.pop("particle_sets")
    return data


def a_packing(path):
    """A valid packing file of the smoke scene at ``path`` (its own generated beads, at rest)."""
    import numpy as np

    from demxval.scenarios.packing import Packing

    sc = load_scenario(SCENE)
    n = len(sc.particles)
    write_packing(path, Packing(np.array(sc.domain.lo), np.array(sc.domain.hi), tuple(sc.domain.periodic),
                                [p.material for p in sc.particles], sc.radii(), sc.positions(), np.zeros((n, 3)),
                                np.zeros((n, 3)), [{"name": w.name, "point": list(w.point), "normal": list(w.normal),
                                                    "stress": None} for w in sc.walls], {"engine": "test"}))
    return path


def problems_for(tmp_path, file) -> str:
    data = packed_scene()
    data["packing"] = {"file": file}
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "scene.toml", tmp_path)
    return "\n".join(err.value.problems)


def in_subprocess(code: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    """Run ``code`` in its own interpreter (a FIFO read blocks forever: the test must end anyway)."""
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running after {timeout:g} s")


# ----------------------------------------------------------------------------- issue item 6
def test_a_relative_packing_inside_the_folder_loads(tmp_path):
    (tmp_path / "sub").mkdir()
    a_packing(tmp_path / "sub" / "pk.json")
    (tmp_path / "link.json").symlink_to(tmp_path / "sub" / "pk.json")  # a link that stays inside is fine
    for name in ("sub/pk.json", "link.json", "./sub/pk.json"):
        data = packed_scene()
        data["packing"] = {"file": name}
        assert len(scenario_from_dict(data, "scene.toml", tmp_path).particles) == 200


@pytest.mark.parametrize("file", ["/etc/passwd", "/dev/zero", "/nonexistent/x.json", "../x.json", "sub/../../x.json",
                                  "..", "/"])
def test_absolute_and_parent_paths_are_refused(tmp_path, file):
    assert f"packing.file = {file!r}: {OUTSIDE}" in problems_for(tmp_path, file)


def test_links_leading_out_are_refused_without_telling_whether_the_target_exists(tmp_path):
    (tmp_path / "real.json").symlink_to("/etc/passwd")
    (tmp_path / "none.json").symlink_to("/nonexistent/none.json")
    (tmp_path / "zero.json").symlink_to("/dev/zero")
    msgs = {name: problems_for(tmp_path, name).replace(name, "NAME") for name in ("real.json", "none.json", "zero.json")}
    assert len(set(msgs.values())) == 1 and OUTSIDE in msgs["real.json"]
    absolute = {f: problems_for(tmp_path, f).replace(f, "NAME") for f in ("/etc/passwd", "/nonexistent/none.json")}
    assert len(set(absolute.values())) == 1 and set(absolute.values()) == set(msgs.values())


def test_a_fifo_in_the_folder_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "pipe.json")
    proc = in_subprocess(f"""
import tomllib
from demxval.scenarios import ScenarioError, library_path, scenario_from_dict
data = tomllib.loads(library_path({SCENE!r}).read_text()); data.pop("particle_sets")
data["packing"] = {{"file": "pipe.json"}}
try:
    scenario_from_dict(data, "scene.toml", {str(tmp_path)!r})
except ScenarioError as err:
    print(err)
""")
    assert "not a regular file" in proc.stdout, proc.stdout + proc.stderr


def test_devices_and_big_files_are_not_read(tmp_path):
    with pytest.raises(ValueError, match="not a regular file"):
        read_bounded("/dev/zero", 1000, "packing file")
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(65 * 2**20)  # sparse: no disk used
    assert "is 68157440 bytes; a packing file is at most 67108864" in problems_for(tmp_path, "big.json")


def test_a_long_path_is_a_scenario_error(tmp_path):
    msg = problems_for(tmp_path, "x" * 5000)
    assert "packing.file = 'xxx" in msg and "1 to 255 characters" in msg and len(msg) < 400


def test_garbled_packing_files_name_what_is_wrong(tmp_path):
    pk = a_packing(tmp_path / "pk.json")
    text = pk.read_text()
    for name, body in {"trunc.json": text[: len(text) // 2], "nan.json": text.replace('"radius": [', '"radius": [NaN, ', 1),
                       "shape.json": text.replace('"position": [[', '"position": [[1.0, ', 1),
                       "types.json": text.replace('"material": ["glass"', '"material": [5', 1),
                       "deep.json": "[" * 100_000 + "]" * 100_000}.items():
        (tmp_path / name).write_text(body)
        msg = problems_for(tmp_path, name)
        assert f"packing.file = {name!r}" in msg, msg
    with pytest.raises(ValueError, match="non-finite"):
        read_packing(tmp_path / "nan.json")


# ----------------------------------------------------------------------------- issue item 5
def test_library_scenes_are_always_loaded_from_the_library(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = library_path("pair-elastic").read_text().replace("friction = 0.22", "friction = 0.9")
    (tmp_path / "pair-elastic").write_text(text)
    (tmp_path / "pair-damped").mkdir()  # a folder of a library name crashed `report` with IsADirectoryError
    assert load_scenario("pair-elastic").contact.friction == 0.22
    assert load_scenario("pair-damped").meta.name == "pair-damped"
    assert load_scenario(tmp_path / "pair-elastic").contact.friction == 0.9  # a path is a path


def test_regress_takes_library_scenes(tmp_path, monkeypatch):
    """They name scenes by bare name: a same-named local file or folder changes nothing."""
    from demxval.studies.regress import scenario_path

    monkeypatch.chdir(tmp_path)
    (tmp_path / "pair-elastic").write_text("not a scenario")
    (tmp_path / "oedo-smoke-55kpa").mkdir()
    assert scenario_path("oedo-smoke-55kpa") == library_path("oedo-smoke-55kpa")
    assert scenario_path("pair-elastic") == library_path("pair-elastic")


def test_validate_and_translate_say_when_a_bare_name_is_a_local_file(tmp_path):
    text = library_path("pair-elastic").read_text().replace("friction = 0.22", "friction = 0.9")
    (tmp_path / "pair-elastic").write_text(text)
    run = lambda *a: subprocess.run([sys.executable, "-m", "demxval.cli", *a], cwd=tmp_path, capture_output=True,
                                    text=True, timeout=120)
    proc = run("validate", "pair-elastic")
    assert proc.returncode == 0 and "is the file ./pair-elastic of the working folder (not the library scene" in proc.stderr
    proc = run("translate", "pair-elastic", "--engine", "liggghts", "--out", str(tmp_path / "out"))
    assert proc.returncode == 0 and "./pair-elastic" in proc.stderr and "0.9" in (tmp_path / "out" / "in.liggghts").read_text()
    proc = run("validate", "pair-damped")  # no local file: the library, no note
    assert proc.returncode == 0 and "note" not in proc.stderr
