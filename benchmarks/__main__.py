"""``python -m benchmarks``: run sweeps and report their results.

    python -m benchmarks run --methods bb-trpl ppo --tasks Reacher5d-dense --seeds 0 1 2 \\
        --env-steps 200000 [--eval-every 10000] [--eval-episodes 10] [--results DIR] \\
        [--set bb-trpl.episodes_per_iteration=38] [--workers N] [--executor local|ray] \\
        [--ray-address ADDR] [--time-limit SECONDS] [--threads N]
    python -m benchmarks run --sweep benchmarks/sweeps/example.toml [--workers N] ...
    python -m benchmarks report RESULTS_DIR --out DIR [--reference et] [--threshold 0.5 ...]
    python -m benchmarks list

``run`` exits with 1 when a run failed, with 130 when the sweep was interrupted (Ctrl-C, or
SIGTERM as a scheduler sends it: the runs stop, rerun the same command to resume), else 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

DEFAULT_RESULTS = Path("runs/benchmarks")
_WHAT = ("methods", "tasks", "seeds", "env_steps", "eval_every", "eval_episodes")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.split("\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run (or resume) a sweep")
    what = run.add_argument_group("what to run (or --sweep FILE with the same fields)")
    what.add_argument("--sweep", type=Path, help="TOML sweep file (see benchmarks/sweep.py)")
    what.add_argument("--methods", nargs="+")
    what.add_argument("--tasks", nargs="+")
    what.add_argument("--seeds", nargs="+", type=int)
    what.add_argument("--env-steps", type=int, help="budget per run in step-env transitions")
    what.add_argument(
        "--eval-every", type=int, help="env steps between evaluations (default: env steps / 20)"
    )
    what.add_argument("--eval-episodes", type=int, help="episodes per evaluation (default 10)")
    what.add_argument(
        "--set",
        dest="assignments",
        action="append",
        default=[],
        metavar="METHOD.NAME=VALUE",
        help="override a method's hyperparameter",
    )
    run.add_argument(
        "--results",
        type=Path,
        help=f"results root (default: the sweep file's, else {DEFAULT_RESULTS})",
    )
    run.add_argument("--executor", default="local", choices=("local", "ray"))
    run.add_argument("--workers", type=int, help="parallel runs (default: available cores)")
    run.add_argument(
        "--threads",
        type=int,
        help="torch threads per run (default: 1 with several workers or Ray, else all cores)",
    )
    run.add_argument("--ray-address", help="Ray cluster address (default: start a local one)")
    run.add_argument(
        "--time-limit",
        type=float,
        metavar="SECONDS",
        help="stop each run at its first checkpoint after this long",
    )

    report = commands.add_parser("report", help="IQM / CI report of a results directory")
    report.add_argument("results", type=Path)
    report.add_argument("--out", type=Path, required=True, help="directory for report.md + PNGs")
    report.add_argument(
        "--reference", default="et", help="method compared against each baseline (default: et)"
    )
    report.add_argument(
        "--threshold",
        dest="thresholds",
        type=float,
        nargs="+",
        default=[0.5],
        help="normalised score(s) for env-steps-to-threshold tables (default 0.5)",
    )
    report.add_argument("--reps", type=int, default=2000, help="bootstrap replications")
    report.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    report.add_argument("--points", type=int, default=41, help="env-step grid points of curves")
    report.add_argument(
        "--at-steps",
        type=int,
        nargs="+",
        default=[],
        help="also tabulate every method's IQM score at these env-step counts",
    )

    commands.add_parser("list", help="list methods and tasks")
    return parser


def _sweep_from_args(args, parser):
    from benchmarks.sweep import Sweep, from_toml, pairs_by_method, parse_assignment

    given = [name for name in _WHAT if getattr(args, name) is not None]
    if args.sweep is not None:
        if given or args.assignments:
            parser.error(
                "--sweep FILE holds the whole sweep; do not combine it with "
                "--methods, --tasks, --seeds, --env-steps, --eval-* or --set"
            )
        sweep, results = from_toml(args.sweep)
        return sweep, args.results or results or DEFAULT_RESULTS
    missing = [
        f"--{n.replace('_', '-')}"
        for n in ("methods", "tasks", "seeds", "env_steps")
        if getattr(args, n) is None
    ]
    if missing:
        parser.error(f"give --sweep FILE or all of {', '.join(missing)}")
    overrides: dict[str, dict] = {}
    for text in args.assignments:
        method, name, value = parse_assignment(text)
        overrides.setdefault(method, {})[name] = value
    sweep = Sweep(
        methods=tuple(args.methods),
        tasks=tuple(args.tasks),
        seeds=tuple(args.seeds),
        env_steps=args.env_steps,
        eval_every=args.eval_every,
        eval_episodes=10 if args.eval_episodes is None else args.eval_episodes,
        overrides=pairs_by_method(overrides),
    )
    return sweep, args.results or DEFAULT_RESULTS


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        from benchmarks.methods import METHODS
        from benchmarks.tasks import TASKS

        print("methods:\n" + "\n".join(f"  {m.name:<8} {m.summary}" for m in METHODS.values()))
        print("tasks:")
        for t in TASKS.values():
            train = f" (step methods train on {t.step_train_id})"
            if t.step_train_id == t.step_id:
                train = ""
            print(f"  {t.name:<21} {t.episodic_id} | {t.step_id}{train}")
        return 0
    if args.command == "report":
        from benchmarks.report import ReportConfig, write_report

        config = ReportConfig(
            reference=args.reference,
            thresholds=tuple(args.thresholds),
            reps=args.reps,
            seed=args.seed,
            points=args.points,
            at_steps=tuple(args.at_steps),
        )
        path = write_report(args.results, args.out, config)
        print(f"report: {path}")
        return 0
    from benchmarks.executors import run_sweep
    from benchmarks.spec import check_time_limit

    try:
        sweep, results = _sweep_from_args(args, parser)
        specs = sweep.specs()
        check_time_limit(args.time_limit)
    except ValueError as error:
        parser.error(str(error))
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a scheduler's stop = Ctrl-C
    try:
        outcomes = run_sweep(
            specs,
            results,
            executor=args.executor,
            workers=args.workers,
            ray_address=args.ray_address,
            time_limit=args.time_limit,
            threads=args.threads,
        )
    except KeyboardInterrupt:
        print("sweep interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 1 if any(o.status == "failed" for o in outcomes) else 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


if __name__ == "__main__":
    sys.exit(main())
