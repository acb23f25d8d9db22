"""The ``demxval regress`` verb: its arguments, and the run of :mod:`demxval.studies.regress` they ask for
(the study measures and compares; this prints and chooses the exit status)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from .status import Status
from .studies.regress import (ALIASES, DEFAULT_BASELINE, REGRESS_SUITES, compare, format_table, format_tiers,
                              make_baseline, read_baseline, run_regress)


def regress_main(args) -> int:
    """``demxval regress``: 0 if every metric holds, 1 on a regression, 2 on a usage problem."""
    from .runs_cli import SETUP_ERRORS, execution_options

    suite = ALIASES.get(args.suite, args.suite)
    if suite not in REGRESS_SUITES:
        print(f"unknown regress suite {args.suite!r}; known: {', '.join([*REGRESS_SUITES, *ALIASES])}", file=sys.stderr)
        return 2
    baseline_path = Path(args.baseline)
    baseline = None
    if not args.update:
        try:
            baseline = read_baseline(baseline_path)
        except ValueError as err:
            print(f"demxval regress: {err}", file=sys.stderr)
            return 2
    engines = args.engines.split(",") if args.engines else None
    with tempfile.TemporaryDirectory(prefix="demxval-regress-") as tmp:
        try:
            rows, status, versions, repro = run_regress(suite, engines, Path(args.store or tmp), args.timeout,
                                                        baseline, **execution_options(args))
        except SETUP_ERRORS as err:
            print(f"demxval regress: {err}", file=sys.stderr)
            return 2
    bad = {k: s for k, s in status.items() if Status(s).failed}
    if args.update:
        return _update(baseline_path, suite, rows, versions, bad)
    table = compare(baseline, rows, status, versions, repro, engines)
    print(format_tiers(repro))
    print(format_table(table))
    failed = sum(r["verdict"] == "FAIL" for r in table)
    print(f"regression check against {baseline_path}: {'FAILED' if failed else 'passed'}"
          f"{f' ({failed} metric(s))' if failed else ''}")
    return 1 if failed else 0


def _update(path: Path, suite: str, rows, versions, bad) -> int:
    if bad:
        print("not updating the baseline: runs did not succeed: " + ", ".join(f"{e} {s}: {st}" for (s, e), st in bad.items()),
              file=sys.stderr)
        return 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(make_baseline(suite, rows, versions), indent=1, sort_keys=True) + "\n")
    print(f"baseline written: {path} ({len(rows)} metrics; engines: "
          f"{', '.join(f'{e} {v}' for e, v in sorted(versions.items()))})")
    return 0


def add_regress_parser(sub) -> None:
    """The ``regress`` verb."""
    from .runs_cli import add_execution_options

    r = sub.add_parser("regress", help="run a small suite and compare every metric with a committed baseline")
    r.add_argument("--suite", default="regress-smoke", help="regress suite (default regress-smoke, alias smoke)")
    r.add_argument("--baseline", default=str(DEFAULT_BASELINE), help=f"baseline file (default {DEFAULT_BASELINE})")
    r.add_argument("--update", action="store_true", help="rewrite the baseline from this run (engine versions, machine)")
    r.add_argument("--store", default=None, help="reuse the complete runs of this run store (default: run afresh)")
    r.add_argument("--engines", default=None, help="comma-separated subset of engines")
    r.add_argument("--timeout", type=float, default=600.0, help="per-run timeout in seconds")
    add_execution_options(r)
    r.set_defaults(func=regress_main)
