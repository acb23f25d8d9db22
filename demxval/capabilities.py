"""The engine table (found, version), the capability table (engine x feature), the engines' limits,
and what each engine will do with one scene before it runs."""

from __future__ import annotations

from .adapters import ENGINES, get_adapter
from .runner import discover
from .scenarios import Scenario
from .scenarios.model import FEATURES


def _adapters() -> dict:
    out = {}
    for engine in ENGINES:
        try:
            out[engine] = get_adapter(engine)
        except ImportError:
            continue
    return out


def capability_rows() -> dict[str, dict[str, str]]:
    """feature -> engine -> support text, straight from the adapters' declarations."""
    rows: dict[str, dict[str, str]] = {f: {} for f in FEATURES}
    for engine, adapter in _adapters().items():
        for f in FEATURES:
            rows[f][engine] = str(adapter.support(f))
    return rows


def limit_rows() -> list[dict[str, str]]:
    """One row per declared limit (engine, field, what it takes, what happens outside, why)."""
    return [{"engine": engine, "field": lim.field, "allowed": lim.allowed, "outside": lim.level, "why": lim.reason}
            for engine, adapter in _adapters().items() for lim in adapter.limits]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def capability_markdown() -> str:
    """The capability table and the limits table as Markdown (docs/capabilities.md is this output)."""
    rows = capability_rows()
    engines = [e for e in ENGINES if any(e in r for r in rows.values())]
    out = ["| feature | " + " | ".join(engines) + " |", "|---|" + "---|" * len(engines)]
    for f, r in rows.items():
        out.append(f"| `{f}` | " + " | ".join(r.get(e, "") for e in engines) + " |")
    out += ["", "## Limits", "",
            "Bounds on a scene's values, per engine (`limits` beside `capabilities` in each adapter). Outside a "
            "limit the engine refuses the scene (*unsupported*: the run is not started, its status says why), runs "
            "an approximation (*approximated*: flagged beside every number), or runs as asked (*note*: what it "
            "does there). `demxval validate FILE --engines all` says which a scene reaches.", "",
            "| engine | field | allowed | outside | why |", "|---|---|---|---|---|"]
    out += [f"| {r['engine']} | `{r['field']}` | {_cell(r['allowed'])} | {r['outside']} | {_cell(r['why'])} |"
            for r in limit_rows()]
    return "\n".join(out) + "\n"


def engine_lines() -> list[str]:
    """One line per engine: version, or why it is missing and how to install it."""
    lines = []
    for engine in ENGINES:
        info = discover(engine)
        lines.append(f"{engine:9s} {info.version if info.available else info.missing}")
    return lines


def assessment_lines(scenario: Scenario, engines: list[str]) -> list[str]:
    """What each engine will do with the scene, from the declarations alone (no engine is started).

    One line per engine: "runs", "runs, approximated" or "unsupported", then one indented line
    per unsupported, approximated or noted feature and limit, with why and the scene's numbers.
    """
    adapters = _adapters()
    lines = []
    for engine in engines:
        if engine not in adapters:
            lines.append(f"  {engine:9s} adapter unavailable")
            continue
        found = adapters[engine].assess(scenario)
        verdict = "unsupported" if found.unsupported else ("runs, approximated" if found.approximated else "runs")
        lines.append(f"  {engine:9s} {verdict}")
        lines += [f"      unsupported: {u}" for u in found.unsupported]
        lines += [f"      approximated: {name}: {s.reason}" for name, s in found.approximated.items()]
        lines += [f"      note: {name}: {text}" for name, text in found.notes.items()]
    return lines
