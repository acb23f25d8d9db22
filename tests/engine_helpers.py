"""What the engine test modules share: run a scene on a real engine and read it, start a library
scene from a packing file, and the failure checks every adapter with a command-line engine passes."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from demxval.adapters.base import EngineInfo, ReadError, execute
from demxval.scenarios import library_path, load_scenario, scenario_from_dict


#: [s] a hung engine fails its test after this; the longest test runs (smoke packings on YADE) take ~30 s
RUN_TIMEOUT = 300


def run(adapter, info, sc, workdir, variant=None, timeout=RUN_TIMEOUT):
    """Run a scene on the real engine: (results, run record); the test fails with the log tail if the run did."""
    rec = execute(adapter.translate(sc, variant), info, workdir, timeout=timeout)
    assert rec.status == "ok", f"{rec.message}\n{rec.log_tail}"
    return adapter.read_results(sc, workdir), rec


def from_packing(path, stages, probes=None, name="oedo-smoke-10kpa"):
    """The library scene ``name`` started from a packing file, with other stages (and probes; None:
    the library scene's)."""
    data = tomllib.loads(library_path(name).read_text())
    data.pop("particle_sets")
    data.update(packing={"file": Path(path).name}, stages=stages)
    if probes is not None:
        data["probes"] = probes
    return scenario_from_dict(data, f"{name} from {path}", Path(path).parent)


def check_hertz_convergence(adapter, info, tmp_path, name, hertz_errors, tol):
    """Errors of library scene ``name`` against closed-form Hertz (``hertz_errors(sc, res)``: F_max,
    delta_max, t_c) at T_c/25 ... T_c/400: within 2 ``tol`` at the coarsest, falling as dt^2."""
    base = load_scenario(name)
    rows = []
    for n in (25, 50, 100, 200, 400):
        sc = base.with_changes(timestep={"fraction": 1.0 / n, "of": "hertz"})
        res, rec = run(adapter, info, sc, tmp_path / str(n))
        rows.append((n, hertz_errors(sc, res), rec.wall_time))
    for n, err, wall in rows:
        print(f"{name} T_c/{n}: " + " ".join(f"{k} {v:+.2e}" for k, v in err.items()) + f" wall {wall:.2f} s")
    for key in ("F_max", "delta_max", "t_c"):
        errs = [abs(err[key]) for _, err, _ in rows]
        assert errs[0] < 2 * tol and errs[-1] < 1e-5, (key, errs)
        assert errs[0] / errs[-1] > 100  # second order: (400/25)^2 = 256


# ----------------------------------------------------------------------------- failures
def check_missing_binary(adapter, monkeypatch):
    """A command that does not exist: not installed, with the adapter's install hint."""
    monkeypatch.setenv(adapter.env_var, f"/nonexistent/{adapter.default_argv()[0]}")
    info = adapter.discover()
    assert not info.available and info.missing.startswith("not installed")
    assert adapter.install_hint in info.missing


def check_bad_binary(adapter, monkeypatch, tmp_path):
    """A command without a version banner is unusable; a run of it fails and leaves nothing to read."""
    monkeypatch.setenv(adapter.env_var, "/bin/false")
    info = adapter.discover()
    assert not info.available and "unusable" in info.missing  # no version banner
    sc = load_scenario("pair-elastic")
    rec = execute(adapter.translate(sc), EngineInfo(adapter.name, ("/bin/false",)), tmp_path)
    assert rec.status == "failed" and rec.returncode == 1
    with pytest.raises(ReadError, match="wrote no probe0.dump"):
        adapter.read_results(sc, tmp_path)


def check_engine_error(adapter, info, tmp_path):
    """A bead leaving the box: the engine's error is a failed run with its log tail, and its
    partial output is never read as a result."""
    base = load_scenario("pair-elastic")
    parts = base.model_dump(mode="json")["particles"]
    parts[0]["velocity"], parts[1]["velocity"] = [0.0, 0.0, 0.0], [100.0, 0.0, 0.0]  # leaves the box
    sc = base.with_changes(particles=parts, timestep={"value": 1e-8}, run={"duration": 3e-5})
    rec = execute(adapter.translate(sc), info, tmp_path, timeout=120)
    assert rec.status == "failed" and "ERROR: Lost atoms" in rec.log_tail
    with pytest.raises(ReadError):
        adapter.read_results(sc, tmp_path)


def check_truncated_output(adapter, info, tmp_path):
    """A probe dump cut in half is a read error, not a shorter result."""
    sc = load_scenario("pair-elastic")
    run(adapter, info, sc, tmp_path)
    dump = tmp_path / "probe0.dump"
    text = dump.read_text()
    dump.write_text(text[: len(text) // 2])
    with pytest.raises(ReadError, match="truncated|incomplete"):
        adapter.read_results(sc, tmp_path)
