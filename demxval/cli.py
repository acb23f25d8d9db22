"""The ``demxval`` command line: validate, translate, engines, run, report."""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from pathlib import Path

from .scenarios import ScenarioError, library_names, load_scenario, load_scenarios, locate, scenario_files
from .studies import DEFAULT as DEFAULT_SUITE
from .studies import get_study, study_names



def _located(arg: str):
    """What an argument names (:func:`locate`: a path, or a library name); a note on stderr when a
    bare name is a file of the working folder."""
    target, note = locate(arg)
    if note:
        print(note, file=sys.stderr)
    return target


def _load(arg: str):
    """The scenario an argument names; :class:`ScenarioError` if it cannot be used."""
    return load_scenario(_located(arg))


def _validate(args) -> int:
    from .metrics.convergence import timestep_warnings
    from .reports.tolerances import COARSE_RAYLEIGH, COARSE_TIMESTEP

    engines = _engine_list(args.engines)
    status = 0
    for path, target in _validated_files(args.files):
        if isinstance(target, ScenarioError):
            print(target, file=sys.stderr)
            status = 1
            continue
        try:
            scenes = load_scenarios(target)
        except ScenarioError as err:
            print(err, file=sys.stderr)
            status = 1
            continue
        if scenes[0].meta.family is not None:
            print(f"{path}: ok  family {scenes[0].meta.family.name!r} of {len(scenes)} members")
        for sc in scenes:
            where = f"  member {sc.meta.name}" if sc.meta.family is not None else f"{path}"
            print(f"{where}: ok  name={sc.meta.name}  hash={sc.content_hash()}")
            print(f"  dt = {sc.dt:.6g} s ({sc.dt / sc.rayleigh_time():.3g} T_Rayleigh), steps = {sc.n_steps}")
            print(f"  features: {', '.join(sorted(sc.features()))}")
            for warning in timestep_warnings(sc, COARSE_TIMESTEP.rel, COARSE_RAYLEIGH.rel):
                print(f"  warning: {warning}")
            if engines:
                from .capabilities import assessment_lines  # the adapters (pandas...): only when asked

                print("  engines (declared capabilities and limits; nothing is run):")
                print("\n".join(assessment_lines(sc, engines)))
    return status


def _validated_files(args: list[str]) -> list:
    """What ``demxval validate`` checks, in the order given: each argument as ``demxval run`` takes it (a file
    or library name as it is; a folder's ``*.toml`` and a glob's files, :func:`scenario_files`), or the
    :class:`ScenarioError` of one that names nothing; each as (what to call it, what to load)."""
    out: list = []
    for arg in args:
        target = _located(arg)
        if Path(target).is_dir() or (any(c in str(target) for c in "*?[") and not Path(target).exists()):
            try:
                out += [(str(f), f) for f in scenario_files([str(target)])]
            except ScenarioError as err:
                out.append((arg, err))
        else:
            out.append((arg, target))  # a missing or unreadable file says why when it is loaded
    return out


def _engine_list(text: str | None) -> list[str]:
    """The engines of an ``--engines`` that :func:`runs_cli.engine_names` checked (none: [])."""
    return text.split(",") if text else []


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


def _schema(args) -> int:
    import json

    from .scenarios.schema import scenario_schema

    text = json.dumps(scenario_schema(), indent=1, sort_keys=True) + "\n"
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out} (first line of a scenario file: #:schema {args.out})", file=sys.stderr)
    else:
        sys.stdout.write(text)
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
    if args.suite not in study_names():
        print(f"unknown suite {args.suite!r}; known: {', '.join(study_names())}", file=sys.stderr)
        return 2
    if get_study(args.suite).takes_inputs:  # a study of the user's own files (``user``): `demxval run` gives them
        print(f"demxval report: the {args.suite} study runs your files: demxval run FILE|DIR|GLOB ...", file=sys.stderr)
        return 2
    return _study(args, args.suite, None, "report")


def _run(args) -> int:
    from .studies.user import scenes

    try:
        for arg in args.inputs:
            _located(arg)  # the note, as validate and translate give it
        inputs = scenes(args.inputs)  # every file validated before any engine starts
    except ScenarioError as err:
        print(err, file=sys.stderr)
        return 1
    print(f"{len(inputs)} scene(s) from {len(args.inputs)} input(s)", file=sys.stderr)
    return _study(args, "user", inputs, "run")


def _study(args, name: str, inputs, verb: str) -> int:
    """Run a registered study with the command line's execution options; the exit status (0: every run
    gave its result; 1: some failed, the report written all the same; 2: set-up error; 130: interrupted)."""
    from .runs_cli import SETUP_ERRORS, execution_options
    from .studies import run_study

    engines = _engine_list(args.engines) or None
    try:
        done = run_study(name, Path(args.out), Path(args.store), engines=engines, timeout=args.timeout,
                         inputs=inputs, **execution_options(args))
    except SETUP_ERRORS as err:
        print(f"demxval {verb}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ndemxval {verb}: interrupted; finished runs are kept in {args.store} and reused next time",
              file=sys.stderr)
        return 130
    print(f"report written: {done.path}")
    return _failed_runs(done, verb)


#: exit status of `demxval report` and `demxval run` when a run failed (the report is still written)
RUNS_FAILED = 1


def _failed_runs(done, verb: str = "report") -> int:
    """0, or :data:`RUNS_FAILED` after a line on stderr counting the failed runs by status: runs that
    failed (``StudyReport.failures``) and runs that ended ok but measured nothing
    (``StudyReport.failing_verdicts``: "unmeasurable")."""
    failures = done.failures
    verdicts = done.failing_verdicts
    if not failures and not verdicts:
        return 0
    by_status = Counter(o.record.status for o in failures) + Counter(r["verdict"] for r in verdicts)
    runs = len({o.key or id(o) for o, _ in done.outcomes})
    print(f"demxval {verb}: {sum(by_status.values())} of {runs} run(s) failed ("
          + ", ".join(f"{n} {s}" for s, n in sorted(by_status.items()))
          + f"); the report lists them with their log tails: {done.path}", file=sys.stderr)
    return RUNS_FAILED


def _matrix_options(p: argparse.ArgumentParser) -> None:
    """What report and run share: report folder, run store, engines, timeout, execution options."""
    from .runs_cli import add_execution_options, engine_names, positive_seconds

    p.add_argument("--out", default="demxval-report", help="report folder (default: ./demxval-report)")
    p.add_argument("--store", default="demxval-runs", help="run store folder (default: ./demxval-runs)")
    p.add_argument("--engines", type=engine_names, default=None,
                   help="comma-separated subset of engines (default, or all: every engine)")
    p.add_argument("--timeout", type=positive_seconds, default=600.0, help="per-run timeout in seconds (> 0)")
    add_execution_options(p)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    from .adapters import ENGINES
    from .runs_cli import engine_names

    p = argparse.ArgumentParser(prog="demxval", description="Cross-validate DEM engines on one scenario format.")
    sub = p.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("validate", help="check scenario files (paths, or library names: " + ", ".join(library_names()) + ")")
    v.add_argument("files", nargs="+")
    v.add_argument("--engines", type=engine_names, default=None, metavar="all|E1,E2",
                   help="also say, per engine, whether it will run the scene, approximate it or refuse it, and why "
                        "(from the adapters' declared capabilities and limits; nothing is run)")
    v.set_defaults(func=_validate)
    t = sub.add_parser("translate", help="write an engine's input files for a scenario, without running them")
    t.add_argument("scenario")
    t.add_argument("--engine", required=True, choices=ENGINES)
    t.add_argument("--out", required=True, help="folder to write into (created if needed)")
    t.add_argument("--variant", default=None, help="an adapter variant, e.g. native_damping")
    t.add_argument("--force", action="store_true", help="overwrite files that already exist in --out")
    t.set_defaults(func=_translate)
    s = sub.add_parser("schema", help="the JSON Schema of the scenario format (for editors: taplo's #:schema)")
    s.add_argument("--out", default=None, help="write it to this file instead of standard output")
    s.set_defaults(func=_schema)
    e = sub.add_parser("engines", help="engines found, their versions and capability table")
    e.add_argument("--markdown", action="store_true")
    e.set_defaults(func=_engines)
    r = sub.add_parser("report", help="run a suite on every installed engine and write the report")
    r.add_argument("--suite", default=DEFAULT_SUITE,
                   help=f"named study (default: {DEFAULT_SUITE}, the first look); one of: "
                        f"{', '.join(n for n in study_names() if n != 'user')}")
    _matrix_options(r)
    r.set_defaults(func=_report)
    u = sub.add_parser("run", help="run your scenario files on every engine that supports them and write the report")
    u.add_argument("inputs", nargs="+", metavar="FILE|DIR|GLOB",
                   help="scenario files, folders (their *.toml), globs (quote them) or library names; families expand")
    _matrix_options(u)
    u.set_defaults(func=_run)
    from .runs_cli import add_runs_parser

    add_runs_parser(sub)
    from .regress_cli import add_regress_parser

    add_regress_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``demxval`` console script."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
