"""The ``demxval`` command line: validate, translate, engines, run, report."""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from pathlib import Path

from .scenarios import ScenarioError, library_names, load_scenario, locate
from .studies import DEFAULT as DEFAULT_SUITE
from .studies import study_names



def _load(arg: str):
    """The scenario an argument names (a path, or a library name); a note on stderr when a bare
    name is a file of the working folder. :class:`ScenarioError` if it cannot be used."""
    target, note = locate(arg)
    if note:
        print(note, file=sys.stderr)
    return load_scenario(target)


def _validate(args) -> int:
    status = 0
    for path in args.files:
        try:
            sc = _load(path)
        except ScenarioError as err:
            print(err, file=sys.stderr)
            status = 1
            continue
        print(f"{path}: ok  name={sc.meta.name}  hash={sc.content_hash()}")
        print(f"  dt = {sc.dt:.6g} s ({sc.dt / sc.rayleigh_time():.3g} T_Rayleigh), steps = {sc.n_steps}")
        print(f"  features: {', '.join(sorted(sc.features()))}")
    return status


def _translate(args) -> int:
    from .adapters import get_adapter
    from .adapters.base import UnsupportedFeatures, write_job
    from .translate import job_readme

    try:
        sc = _load(args.scenario)
    except ScenarioError as err:
        print(err, file=sys.stderr)
        return 1
    adapter = get_adapter(args.engine)
    try:
        job = adapter.translate(sc, args.variant)
    except (UnsupportedFeatures, ValueError) as exc:
        print(f"demxval translate: {args.engine}: {exc}; nothing written", file=sys.stderr)
        return 2
    out = Path(args.out)
    problem = _unwritable(out, [*job.files, "README.md"], args.force)
    if problem:
        print(f"demxval translate: {problem}; nothing written", file=sys.stderr)
        return 2
    write_job(job, out)
    (out / "README.md").write_text(job_readme(sc, adapter, job))
    print(f"wrote {len(job.files)} file(s) for {args.engine} to {out}/ (see {out}/README.md to run them)")
    return 0


def _unwritable(out: Path, names: list[str], force: bool) -> str:
    """Why ``names`` cannot be written into the folder ``out`` ('' if they can)."""
    if out.exists() and not out.is_dir():
        return f"--out {str(out)!r} is a file, not a folder"
    clash = sorted(n for n in names if os.path.lexists(out / n))
    if clash and not force:
        return f"--out {str(out)!r} already holds {', '.join(clash)} (give --force to overwrite)"
    if any((out / n).is_dir() and not (out / n).is_symlink() for n in clash):
        return f"--out {str(out)!r} holds a folder where a file goes"
    return ""


def _engines(args) -> int:
    from .capabilities import capability_markdown, engine_lines

    sys.stdout.write(capability_markdown() if args.markdown else "\n".join(engine_lines()) + "\n")
    return 0


def _report(args) -> int:
    from .studies import run_study

    if args.suite not in study_names():
        print(f"unknown suite {args.suite!r}; known: {', '.join(study_names())}", file=sys.stderr)
        return 2
    from .runs_cli import SETUP_ERRORS, execution_options

    engines = args.engines.split(",") if args.engines else None
    try:
        done = run_study(args.suite, Path(args.out), Path(args.store), engines=engines, timeout=args.timeout,
                         **execution_options(args))
    except SETUP_ERRORS as err:
        print(f"demxval report: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ndemxval report: interrupted; finished runs are kept in {args.store} and reused next time",
              file=sys.stderr)
        return 130
    print(f"report written: {done.path}")
    return _failed_runs(done)


#: exit status of `demxval report` when a run failed (the report is still written)
RUNS_FAILED = 1


def _failed_runs(done) -> int:
    """0, or :data:`RUNS_FAILED` after a line on stderr counting the failed runs by status."""
    failures = done.failures
    if not failures:
        return 0
    by_status = Counter(o.record.status for o in failures)
    runs = len({o.key or id(o) for o in done.outcomes})
    print(f"demxval report: {len(failures)} of {runs} run(s) failed ("
          + ", ".join(f"{n} {s}" for s, n in sorted(by_status.items()))
          + f"); the report lists them with their log tails: {done.path}", file=sys.stderr)
    return RUNS_FAILED


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    from .adapters import ENGINES
    from .runs_cli import engine_names, positive_seconds

    p = argparse.ArgumentParser(prog="demxval", description="Cross-validate DEM engines on one scenario format.")
    sub = p.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("validate", help="check scenario files (paths, or library names: " + ", ".join(library_names()) + ")")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=_validate)
    t = sub.add_parser("translate", help="write an engine's input files for a scenario, without running them")
    t.add_argument("scenario")
    t.add_argument("--engine", required=True, choices=ENGINES)
    t.add_argument("--out", required=True, help="folder to write into (created if needed)")
    t.add_argument("--variant", default=None, help="an adapter variant, e.g. native_damping")
    t.add_argument("--force", action="store_true", help="overwrite files that already exist in --out")
    t.set_defaults(func=_translate)
    e = sub.add_parser("engines", help="engines found, their versions and capability table")
    e.add_argument("--markdown", action="store_true")
    e.set_defaults(func=_engines)
    r = sub.add_parser("report", help="run a suite on every installed engine and write the report")
    r.add_argument("--suite", default=DEFAULT_SUITE,
                   help=f"named study (default: {DEFAULT_SUITE}, the first look); one of: {', '.join(study_names())}")
    r.add_argument("--out", default="demxval-report", help="report folder (default: ./demxval-report)")
    r.add_argument("--store", default="demxval-runs", help="run store folder (default: ./demxval-runs)")
    r.add_argument("--engines", type=engine_names, default=None, help="comma-separated subset of engines")
    r.add_argument("--timeout", type=positive_seconds, default=600.0, help="per-run timeout in seconds (> 0)")
    r.set_defaults(func=_report)
    from .runs_cli import add_execution_options, add_runs_parser

    add_execution_options(r)
    add_runs_parser(sub)
    from .studies.regress import add_regress_parser

    add_regress_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``demxval`` console script."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
