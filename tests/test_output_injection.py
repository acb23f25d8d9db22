"""Output injection (issue 13, item 10): values and keys of a scenario are printed quoted (repr-style)
and capped, so a scenario cannot start a line of output (a forged CI annotation, a fake "ok" line)
nor flood it."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from demxval.scenarios import ScenarioError, library_path, scenario_from_dict
from demxval.scenarios.show import shown

FORGED = "::error file=x::forged"
FAKE_OK = "liggghts  pair-elastic  ok"
BIG = 100_000


def base(name: str) -> dict:
    return tomllib.loads(library_path(name).read_text())


def message(data: dict, name: str) -> str:
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "scene.toml", library_path(name).parent)
    return str(err.value)


def no_forged_line(text: str) -> None:
    for line in text.splitlines():
        assert not line.lstrip().startswith(("::", FAKE_OK)), line


@pytest.mark.parametrize("key", [f"x\n{FORGED}", f"top\n{FAKE_OK}", f"\r{FORGED}", "\x1b[2K\rok", "t" * BIG])
def test_keys_under_a_stages_walls_are_quoted(key):
    data = base("oedo-smoke-55kpa")
    data["stages"][1]["walls"][key] = data["stages"][1]["walls"].pop("top")
    text = message(data, "oedo-smoke-55kpa")
    no_forged_line(text)
    assert "stages[1].walls[" in text and len(text) < 2000
    assert "\x1b" not in text and "\r" not in text


@pytest.mark.parametrize("where", ["meta.name", "materials.name", "unknown key", "unknown value", "particle material",
                                   "unit string", "probe field", "stage kind", "packing file"])
def test_a_100_kB_value_gives_a_short_message(where):
    name = "oedo-smoke-55kpa" if where in ("stage kind", "packing file") else "pair-elastic"
    data, big = base(name), "n" * BIG + f"\n{FORGED}"
    if where == "meta.name":
        data["meta"]["name"] = big
    elif where == "materials.name":
        data["materials"][0]["name"] = big
    elif where == "unknown key":
        data["contact"][big] = 1
    elif where == "unknown value":
        data["contact"]["frictoin"] = big
    elif where == "particle material":
        data["particles"][0]["material"] = big
    elif where == "unit string":
        data["particles"][0]["radius"] = big
    elif where == "probe field":
        data["probes"][0]["fields"] = [big]
    elif where == "stage kind":
        data["stages"][0]["kind"] = big
    else:
        data.pop("particle_sets")
        data["packing"] = {"file": big}
    text = message(data, name)
    no_forged_line(text)
    assert len(text) < 2000, len(text)


def test_the_command_line_prints_no_forged_line(tmp_path):
    text = library_path("oedo-smoke-55kpa").read_text().replace("walls.top.servo", 'walls."lid\\n::error file=x::forged".servo')
    path = tmp_path / "scene.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "demxval.cli", "validate", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1 and "stages[1].walls['lid\\n::error file=x::forged']" in proc.stderr
    no_forged_line(proc.stdout + proc.stderr)


def test_shown_quotes_and_caps():
    assert shown("0.4 mm") == "'0.4 mm'" and shown(0.25) == "0.25" and shown([1.0, 2.0]) == "[1.0, 2.0]"
    assert shown(f"a\n{FORGED}") == repr(f"a\n{FORGED}")
    assert len(shown("x" * BIG)) < 120 and "100000 characters" in shown("x" * BIG)
    assert len(shown({"k": ["v" * BIG] * BIG})) < 200 and len(shown(10**5000)) < 100
