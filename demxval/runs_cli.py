"""Command-line parts for runs at scale: the ``runs`` verb and the execution flags of ``report``."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from .backends import BACKENDS, BackendError
from .cost import DEFAULT_MAX_COST, CostRefused, ask_terminal
from .store import RunStore, StoreError, parse_age

#: errors that stop a matrix before any run starts, with a message meant for the user
SETUP_ERRORS = (StoreError, BackendError, CostRefused)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 (got {n})")
    return n


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (``--timeout -1``, ``nan`` and ``inf`` are refused)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0 (got {text!r})")
    return x


def scheduler_address(text: str) -> str:
    """argparse type: a Dask scheduler address ([tcp://]HOST[:PORT]), checked before anything starts."""
    from .backends import check_backend_args

    try:
        check_backend_args("dask", text)
    except BackendError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--scheduler ")) from None
    return text


def engine_names(text: str) -> str:
    """argparse type: a comma-separated list of known engines, at least one, or ``all`` (``''`` is
    not "all")."""
    from .adapters import ENGINES

    names = list(ENGINES) if text.strip() == "all" else [n.strip() for n in text.split(",")]
    bad = [n for n in names if n not in ENGINES]
    if not text.strip() or bad:
        what = "no engine given" if not text.strip() else f"unknown engine(s) {', '.join(map(repr, bad))}"
        raise argparse.ArgumentTypeError(f"{what}; known: {', '.join(ENGINES)} or all")
    return ",".join(dict.fromkeys(names))


def add_execution_options(p: argparse.ArgumentParser) -> None:
    """--backend, --scheduler, --workers, --cores-per-run, --quiet/--verbose, --max-cost, --yes."""
    g = p.add_argument_group("execution")
    g.add_argument("--backend", choices=BACKENDS, default="pool",
                   help="serial (one run at a time, in this process), pool (local worker processes, the "
                        "default) or dask (a LocalCluster, or the scheduler given by --scheduler)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None, type=scheduler_address,
                   help="address of a running Dask scheduler (e.g. tcp://host:8786); implies --backend dask")
    g.add_argument("--workers", type=positive_int, default=None,
                   help="runs at once (default: this machine's cores / --cores-per-run)")
    g.add_argument("--cores-per-run", type=positive_int, default=1,
                   help="cores per run: MPI ranks for LIGGGHTS and LAMMPS, OpenMP threads for YADE (default 1)")
    v = g.add_mutually_exclusive_group()
    v.add_argument("--quiet", "-q", action="store_true", help="print failures only")
    v.add_argument("--verbose", "-v", action="store_true", help="also print reused runs and run folders")
    g.add_argument("--max-cost", type=float, default=DEFAULT_MAX_COST, metavar="SECONDS",
                   help=f"ask (or, off a terminal, refuse) when the estimated wall time exceeds this "
                        f"(default {DEFAULT_MAX_COST:g} s)")
    g.add_argument("--yes", "-y", action="store_true", help="run whatever the estimated cost")


def execution_options(args) -> dict:
    """The keyword arguments of :func:`demxval.matrix.run_matrix` from parsed flags."""
    return {"backend": args.backend, "scheduler": args.scheduler, "workers": args.workers,
            "cores_per_run": args.cores_per_run, "quiet": args.quiet, "verbose": args.verbose,
            "max_cost": args.max_cost, "yes": args.yes, "ask": ask_terminal if sys.stdin.isatty() else None}


# ----------------------------------------------------------------------------- demxval runs
def add_runs_parser(sub) -> None:
    """The ``runs`` verb: list, show KEY, prune."""
    r = sub.add_parser("runs", help="list, show and prune the runs of a run store")
    r.add_argument("--store", default="demxval-runs", help="run store folder (default: ./demxval-runs)")
    rs = r.add_subparsers(dest="runs_cmd", required=True)
    ls = rs.add_parser("list", help="one line per stored run: key, state, engine, scene, stage, wall time, age")
    ls.add_argument("--engine", default=None)
    ls.add_argument("--json", action="store_true", help="as JSON lines")
    sh = rs.add_parser("show", help="everything stored about one run (a unique key prefix will do)")
    sh.add_argument("key")
    pr = rs.add_parser("prune", help="delete unfinished/failed runs and/or runs older than an age")
    pr.add_argument("--incomplete", action="store_true", help="runs without a completion marker "
                                                              "(interrupted or failed); never those running now")
    pr.add_argument("--older-than", default=None, metavar="AGE", help="e.g. 90m, 12h, 7d")
    pr.add_argument("--derived", action="store_true", help="the values computed from runs (parsed results, "
                                                           "references, figures: .derived/, rebuilt on demand)")
    pr.add_argument("--dry-run", "-n", action="store_true", help="only say what would be deleted")
    r.set_defaults(func=runs_main)


def runs_main(args) -> int:
    """Run the ``runs`` verb; 2 on a store or argument problem."""
    store = RunStore(args.store)
    try:
        store.ensure_store()
        return {"list": _list, "show": _show, "prune": _prune}[args.runs_cmd](store, args)
    except (StoreError, ValueError) as err:
        print(f"demxval runs: {err}", file=sys.stderr)
        return 2


def _age(seconds: float) -> str:
    from .progress import fmt_time

    return fmt_time(seconds).replace(".0s", "s")


def _list(store: RunStore, args) -> int:
    runs = [r for r in store.entries() if args.engine is None or r.engine == args.engine]
    for r in runs:
        if args.json:
            print(json.dumps({"key": r.key, "state": r.state, "status": r.status, "engine": r.engine,
                              "scenario": r.name, "stage": r.identity.get("stage"), "path": str(r.path),
                              "wall_time": r.record.get("wall_time"), "finished": r.finished}))
        else:
            wall = r.record.get("wall_time")
            print(f"{r.key}  {r.state:11s} {r.engine:9s} {r.name:28s} {r.identity.get('stage', '?'):7s} "
                  f"{(f'{wall:.2f} s' if wall else '-'):>10s}  {_age(r.age)} ago")
    if not args.json:
        states = {s: sum(r.state == s for r in runs) for s in ("complete", "corrupt", "failed", "interrupted", "running")}
        print(f"{len(runs)} run(s): " + ", ".join(f"{n} {s}" for s, n in states.items() if n), file=sys.stderr)
    return 0


def _show(store: RunStore, args) -> int:
    r = store.show(args.key)
    ident = dict(r.identity)
    scenario = ident.pop("scenario", {})
    print(f"key        {r.key}\nfolder     {r.path}\nstate      {r.state} ({r.status or 'no record'})")
    print(f"scenario   {scenario.get('meta', {}).get('name', r.name)} (hash {r.provenance.get('scenario_hash', '?')})")
    for k in ("stage", "engine", "engine_version", "adapter_version", "variant", "upstream"):
        print(f"{k:10s} {ident.get(k)}")
    p = r.provenance
    if p:
        cpu = p.get("cpu_time") or {}
        print(f"started    {p.get('start')}  ended {p.get('end')}")
        print(f"wall time  {p.get('engine_wall_time', 0):.3f} s (engine), cpu time "
              f"{cpu.get('total', float('nan')):.3f} s, {p.get('cores')} core(s), backend {p.get('backend')}")
        print(f"machine    {p.get('machine', {}).get('host')}: {p.get('machine', {}).get('cpu')}, "
              f"{p.get('machine', {}).get('cores')} cores")
        print(f"engine     {' '.join(p.get('engine_argv') or [])}")
        print(f"harness    {' '.join(p.get('harness_argv') or [])}")
        print(f"exit       {p.get('exit_status')}")
    if r.record.get("log_tail"):
        print("log tail:\n" + r.record["log_tail"])
    print("files      " + " ".join(sorted(x.name for x in r.path.iterdir())))
    return 0


def _prune(store: RunStore, args) -> int:
    older = parse_age(args.older_than) if args.older_than is not None else None
    if args.derived:
        _prune_derived(store, args.dry_run)
        if not args.incomplete and older is None:
            return 0
    doomed = store.prune(incomplete=args.incomplete, older_than=older, dry_run=args.dry_run)
    for r in doomed:
        print(f"{'would delete' if args.dry_run else 'deleted'} {r.key} {r.state:11s} {r.path}")
    print(f"{len(doomed)} run(s) {'to delete' if args.dry_run else 'deleted'} "
          f"({time.strftime('%Y-%m-%d %H:%M:%S')})", file=sys.stderr)
    return 0


def _prune_derived(store: RunStore, dry_run: bool) -> None:
    import shutil

    from .derived import DERIVED

    folder = store.root / DERIVED
    files = [p for p in folder.rglob("*") if p.is_file()] if folder.is_dir() else []
    size = sum(p.stat().st_size for p in files)
    if not dry_run:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"{'would delete' if dry_run else 'deleted'} {len(files)} derived value(s), {size / 1e6:.1f} MB, "
          f"in {folder}", file=sys.stderr)
