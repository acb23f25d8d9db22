"""The scenario fuzzer: hypothesis feeds the loader mutated library scenes and family files (their
``[family]`` tables expanded into members), mutated TOML text and arbitrary dicts, and counts what
comes out. Run by tests/test_fuzz_scenarios.py in its own process
(memory-limited, time-limited); run it alone for a longer search::

    DEMXVAL_FUZZ_CASES=200000 python -m pytest -s tests/test_fuzz_scenarios.py   # ~10 min on 2 cores
    DEMXVAL_FUZZ_CASES=20000 python tests/fuzz_scenarios.py     # one process, ~2 min

Every case must end, within :data:`CASE_LIMIT` seconds, either in a :class:`Scenario` or in a
:class:`ScenarioError` whose message is bounded and forges no line of output; anything else (another
exception, an "internal error" ScenarioError, a hang, a flood) is a failure, kept with its input.
It prints one JSON object: cases, outcomes by kind, failures (a few of each), times, peak memory.
"""

from __future__ import annotations

import copy
import json
import os
import resource
import signal
import sys
import tempfile
import time
import tomllib
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from demxval.scenarios import ScenarioError, library_path, load_scenarios, scenario_from_text, scenarios_from_dict
from demxval.scenarios.loader import INTERNAL

#: cases of the CI run (the test's default); DEMXVAL_FUZZ_CASES overrides
DEFAULT_CASES = 10_000
#: the fixed seed of every run (DEMXVAL_FUZZ_SEED overrides, to search elsewhere)
DEFAULT_SEED = 20260513
#: longest a case may take [s]: the slowest legitimate case (a crowded particle set giving up after
#: 10 000 attempts per sphere) takes ~1 s alone on this machine
CASE_LIMIT = 10.0
#: longest message a refusal may print, and a line it may not start with (a CI annotation)
MAX_MESSAGE = 20_000
FORGED = ("::", "ok ", "PASSED")

#: scenes mutated (the paper and ci packings are left out: generating them takes 0.3-9 s a case),
#: with weights: the 200-bead packings cost ~30-200 ms a case, a pair ~2 ms
SCENES = {"pair-elastic": 3, "pair-damped": 1, "pair-damped-clamped": 1, "pair-bidisperse": 2, "pair-spin": 2,
          "plane-elastic": 2, "plane-oblique": 2, "oedo-smoke-55kpa": 1, "oedo-box-smoke-55kpa": 1}
#: family files mutated too (their [family] table, the member expansion, a rigid wall): 2-3 members of a
#: one-bead scene, ~5 ms a case; not library scenes, so they live beside the tests that run them
FAMILY_DIR = Path(__file__).parent / "scenes" / "run"
FAMILIES = {"floor-e": 1, "oblique": 1}
_FOLDERS = {**{name: library_path(name).parent for name in SCENES}, **{name: FAMILY_DIR for name in FAMILIES}}
_FILES = {**{name: library_path(name) for name in SCENES}, **{name: FAMILY_DIR / f"{name}.toml" for name in FAMILIES}}
_DICTS = {name: tomllib.loads(path.read_text()) for name, path in _FILES.items()}
for _d in _DICTS.values():  # 20 beads instead of 200: the same code paths, a tenth of the time
    for _ps in _d.get("particle_sets", ()):
        _ps["count"] = 20
_TEXTS = {name: path.read_text() for name, path in _FILES.items()}
_WEIGHTED = [name for name, w in {**SCENES, **FAMILIES}.items() for _ in range(w)]

#: values a mutation puts somewhere: the hostile inputs of issue 13 and their neighbours
HOSTILE = [
    float("inf"), float("-inf"), float("nan"), 1e400, -1e400, 1e300, -1e300, 1e-320, 0.0, -0.0, -1.0, 1.0, 0.5,
    True, False, None, 0, 1, -1, 2**31, 2**63, 10**30, -(10**30), 10**400, 1.5, "", " ", "x", "0.4", "0.4 mm",
    "9**9**9 mm", "10**10**8 mm", "0.4 mm # x", '"x" 0.4 mm', "nan m", "inf m/s", "1e400 m", "-1e400 Pa",
    "0.4 mm" + "a" * 1000, "x" * 5000, "65 GPa/s", "2500", "1 rad", "1e30 GPa", "1e-30 mm", "0 m/s", "-0 s",
    "::error file=x::forged", "x\n::error file=x::forged", "ok  forged", "\x00", "\u202e", "../../etc/passwd",
    "/dev/zero", "/etc/passwd", ".", "..", "pair-elastic", [], {}, [1, 2], [0.0, 0.0], [0.0, 0.0, 0.0, 0.0],
    ["0.4 mm", "x", None], [[0.0, 0.0, 0.0]], {"x": 1}, {"file": "/dev/zero"}, {"file": "../x.json"},
    [{"name": "x"}], list(range(100)), {"::error": 1, "a\nb": {}},
]
_SCALARS = st.one_of(
    st.sampled_from(HOSTILE).map(copy.deepcopy),  # never the shared objects: mutations change values in place
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=40),
    st.from_regex(r"[+-]?[0-9]{0,4}(\.[0-9]{0,3})?([eE][+-]?[0-9]{1,4})? ?(mm|m|s|us|GPa|kPa|kg/m\^3|m/s|m/s\^2|"
                  r"rad/s|Hz|kg/s|Pa|\*\*9|\^9|/0)?", fullmatch=True),
)
_VALUES = st.recursive(_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=12), inner, max_size=4)),
                       max_leaves=6)
#: pieces a TOML mutation inserts
TOML_PIECES = ["[", "]", "[[", "]]", "=", '"', "'", "\n", ",", "{", "}", "#", "inf", "nan", "-inf", "1e400", "**9",
               "\\", "\\u0000", "true", "0x7fffffffffffffffff", "[particles]", "[[walls]]", "[run]\nduration = 1",
               '"\n::error file=x::', "\u00e9", "\udcff", "9" * 50]


# ----------------------------------------------------------------------------- mutations
def paths(node, prefix=()) -> list[tuple]:
    """Every path into a nested dict/list (containers and leaves)."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, (*prefix, i))
    return out


def _parent(root, path):
    node = root
    for k in path[:-1]:
        node = node[k]
    return node


def mutate(data, draw) -> None:
    """One mutation of ``data`` in place: replace, delete, add, rename, duplicate or wrap somewhere."""
    ps = paths(data)
    path = ps[draw(st.integers(0, len(ps) - 1))]
    op = draw(st.sampled_from(["nudge", "nudge", "nudge", "replace", "replace", "replace", "delete", "add", "rename",
                               "duplicate", "wrap"]))
    if not path:  # the root: add a section
        data[draw(st.sampled_from(["gravity", "drag", "packing", "particle_sets", "stages", "run", "family", "zzz"]))] = \
            draw(_VALUES)
        return
    parent, key = _parent(data, path), path[-1]
    value = parent[key]
    if op == "nudge":  # a value of the same type: reaches the checks behind the type checks
        parent[key] = draw(_nudged(value))
    elif op == "replace":
        parent[key] = draw(_VALUES)
    elif op == "delete":
        del parent[key]
    elif op == "add" and isinstance(value, dict):
        value[draw(st.one_of(st.sampled_from(["::error file=x::", "a\nb", "x" * 300, "walls", "top"]),
                             st.text(max_size=8)))] = draw(_VALUES)
    elif op == "rename" and isinstance(parent, dict):
        parent[draw(st.one_of(st.sampled_from(["::error file=x::", "lid\n::error::", "x" * 100_000]),
                              st.text(max_size=8)))] = parent.pop(key)
    elif op == "duplicate" and isinstance(value, list) and value:
        value.extend(copy.deepcopy(value[: draw(st.integers(1, 3))]) * draw(st.integers(1, 50)))
    else:
        parent[key] = [value]


def _nudged(value):
    """A strategy for a value like ``value``: a number scaled or replaced, a unit string re-numbered."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, int):
        return st.one_of(st.integers(-3, 3).map(lambda d: value + d), st.integers(-(2**40), 2**40))
    if isinstance(value, float):
        return st.one_of(st.sampled_from([0.5, 0.9, 1.1, 2.0, -1.0, 10.0, 1e-3, 1e3]).map(lambda f: value * f),
                         st.floats(-1e6, 1e6, allow_nan=False))
    if isinstance(value, str) and " " in value:
        unit = value.split(" ", 1)[1]
        return st.floats(-1e9, 1e9, allow_nan=False).map(lambda x: f"{x!r} {unit}")
    return _VALUES


@st.composite
def mutated_scene(draw) -> tuple[str, dict]:
    name = draw(st.sampled_from(_WEIGHTED))
    data = copy.deepcopy(_DICTS[name])
    for _ in range(draw(st.integers(1, 4))):
        mutate(data, draw)
    return name, data


@st.composite
def mutated_text(draw) -> tuple[str, str]:
    name = draw(st.sampled_from(_WEIGHTED))
    text = _TEXTS[name]
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 12)))
        piece = draw(st.one_of(st.sampled_from(TOML_PIECES), st.text(max_size=6)))
        text = text[:i] + piece + text[j:]
    return name, text


#: the top-level fields of a scenario: each refusal is counted under the one its first problem names
SECTIONS = ("meta", "domain", "materials", "particles", "walls", "contact", "drag", "gravity", "timestep", "run",
            "stages", "probes", "sources", "particle_sets", "packing", "family", "(scenario)")
_DICT_KEYS = st.sampled_from(["meta", "domain", "materials", "particles", "walls", "contact", "drag", "gravity",
                              "timestep", "run", "stages", "probes", "sources", "particle_sets", "packing", "family"])
random_dict = st.dictionaries(st.one_of(_DICT_KEYS, st.text(max_size=6)), _VALUES, max_size=8)


# ----------------------------------------------------------------------------- outcomes
class Hang(Exception):
    """A case ran past :data:`CASE_LIMIT`."""


def _alarm(signum, frame):
    raise Hang()


def kind_of(err: ScenarioError) -> str:
    """The outcome kind of a refusal: the top-level field of its first problem."""
    first = err.problems[0] if err.problems else ""
    if first.startswith("member "):  # a family's member: the field after its name
        first = first.split(": ", 1)[-1]
    if first.startswith("not valid TOML"):
        return "refused: TOML"
    if first.startswith(("no such file", "cannot ", "'")):
        return "refused: file"
    head = first.split(" ", 1)[0].split(":")[0].split(",")[0].split(".")[0].split("[")[0]
    return "refused: " + (head if head in SECTIONS else "(unknown section)")


class Tally:
    """Outcome counts, failures (a few per kind) and times."""

    def __init__(self):
        self.kinds, self.failures, self.slowest = Counter(), [], (0.0, "")
        self.cases, self.t0, self.in_loader = 0, time.perf_counter(), 0.0

    def run(self, label: str, fn, shown_input) -> None:
        self.cases += 1
        t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, CASE_LIMIT)
        try:
            fn()
            kind = "accepted"
        except ScenarioError as err:
            kind = self._refusal(err, shown_input)
        except Hang:
            kind = "FAILED: hang"
            self._fail(kind, shown_input, f"over {CASE_LIMIT} s")
        except BaseException as exc:  # noqa: BLE001 - counting them is the point
            if isinstance(exc, KeyboardInterrupt):
                raise
            kind = f"FAILED: {type(exc).__name__}"
            self._fail(kind, shown_input, str(exc)[:300])
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        dt = time.perf_counter() - t0
        self.in_loader += dt
        if dt > self.slowest[0]:
            self.slowest = (dt, f"{label}: {repr(shown_input)[:200]}")
        self.kinds[f"{label} {kind}"] += 1

    def _refusal(self, err: ScenarioError, shown_input) -> str:
        text = str(err)
        if any(p.startswith(f"(scenario): {INTERNAL}") for p in err.problems):  # input is quoted: never at the start
            self._fail("FAILED: internal", shown_input, text[:500])
            return "FAILED: internal"
        if len(text) > MAX_MESSAGE or any(line.startswith(FORGED) for line in text.splitlines()):
            self._fail("FAILED: message", shown_input, text[:500])
            return "FAILED: message"
        kind = kind_of(err)
        if kind.endswith("(unknown section)") and os.environ.get("DEMXVAL_FUZZ_SHOW_UNKNOWN"):
            print(err.problems[0][:300], file=sys.stderr)
        return kind

    def _fail(self, kind, shown_input, detail) -> None:
        if sum(f["kind"] == kind for f in self.failures) < 5:
            self.failures.append({"kind": kind, "input": repr(shown_input)[:2000], "detail": detail})

    def summary(self) -> dict:
        ru = resource.getrusage(resource.RUSAGE_SELF)
        return {"cases": self.cases, "seconds": round(time.perf_counter() - self.t0, 1),
                "seconds_in_loader": round(self.in_loader, 1),
                "slowest_case_s": round(self.slowest[0], 3), "slowest_case": self.slowest[1],
                "peak_rss_mb": round(ru.ru_maxrss / 1024, 1), "failed": sum(n for k, n in self.kinds.items() if "FAILED" in k),
                "outcomes": dict(sorted(self.kinds.items())), "failures": self.failures}


# ----------------------------------------------------------------------------- the search
def search(cases: int, seed_value: int, workdir: Path) -> dict:
    """Run ``cases`` cases (split over three strategies) from ``seed_value``; the tally's summary."""
    tally = Tally()
    signal.signal(signal.SIGALRM, _alarm)
    n_text, n_dict = cases // 4, cases // 8
    n_scene = cases - n_text - n_dict
    common = dict(deadline=None, database=None, phases=[Phase.generate], derandomize=False,
                  suppress_health_check=list(HealthCheck))

    @seed(seed_value)
    @settings(max_examples=n_scene, **common)
    @given(mutated_scene())
    def scenes(case):
        name, data = case
        tally.run("scene", lambda: scenarios_from_dict(data, name, _FOLDERS[name]), data)

    @seed(seed_value + 1)
    @settings(max_examples=n_text, **common)
    @given(mutated_text(), st.booleans())
    def texts(case, via_file):
        name, text = case
        if via_file:  # the whole file path: bytes that may not be UTF-8, read bounded, a family expanded
            path = workdir / "scene.toml"
            path.write_bytes(text.encode("utf-8", "surrogateescape"))
            tally.run("file", lambda: load_scenarios(path), text)  # a family expands, a scene loads
        else:
            tally.run("text", lambda: scenario_from_text(text, name, workdir), text)

    @seed(seed_value + 2)
    @settings(max_examples=n_dict, **common)
    @given(random_dict)
    def dicts(data):
        tally.run("dict", lambda: scenarios_from_dict(data, "<dict>", workdir), data)

    for run in (scenes, texts, dicts):
        run()
    return tally.summary()


def main(argv: list[str]) -> int:
    """``fuzz_scenarios.py [WORKER WORKERS]``: this worker's share of the cases, from its own seed."""
    worker, workers = (int(argv[0]), int(argv[1])) if len(argv) == 2 else (0, 1)
    cases = int(os.environ.get("DEMXVAL_FUZZ_CASES", DEFAULT_CASES))
    share = cases // workers + (worker < cases % workers)
    seed_value = int(os.environ.get("DEMXVAL_FUZZ_SEED", DEFAULT_SEED)) + 1000 * worker
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)  # a bare name or a relative path resolves here, never in the checkout
        out = search(share, seed_value, Path(tmp))
    out["seed"] = seed_value
    print(json.dumps(out, indent=1))
    return 1 if out["failed"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
