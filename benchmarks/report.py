"""The report of a results directory: IQM with stratified-bootstrap CIs, curves, profiles.

Only finished runs (``done`` marker) count; unfinished ones are listed. Statistics follow
Agarwal et al. (2021) through rliable, on the scores of :mod:`benchmarks.scores`:

- final score of a run: the score of its last evaluation;
- per task and aggregated over the tasks that every method has and that have normalised
  scores: IQM (``metrics.aggregate_iqm``) with a 95% percentile stratified bootstrap CI
  (``library.get_interval_estimates``); aggregates use the seeds a method has on all those
  tasks;
- sample-efficiency curves: each run's score carried forward from its last evaluation at or
  before each point of a grid of ``points`` env-step counts from 0 to the task's largest
  budget; per method, IQM +- CI up to its smallest budget;
- env steps to threshold: for each of ``thresholds``, the first grid point where a method's
  IQM curve reaches it, and per baseline the ratio baseline / reference (``"not reached"`` and
  lower bounds where a curve never gets there);
- probability of improvement of the reference method over each baseline
  (``metrics.probability_of_improvement``, independent stratified bootstrap CI);
- performance profiles (``library.create_performance_profile``).

rliable draws its bootstrap indices from NumPy's global generator, so every estimate here is
made right after ``np.random.seed(config.seed)`` (one rliable call per method or pair, the
generator's previous state restored afterwards): the same data and seed give the same CIs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns
from rliable import library as rly
from rliable import metrics, plot_utils
from scipy import stats

from benchmarks import provenance
from benchmarks.runner import CONFIG, DONE
from benchmarks.scores import REFERENCE_RETURNS, score_kind, scores
from benchmarks.tasks import get_task
from et_agent.checkpoint import write_text_atomic

REPORT = "report.md"
AGGREGATE = "aggregate"
#: normalised scores below this are off the figures' axes: the performance profile starts
#: here and curves are cut here (a step-based method can score -100 on a sparse reward,
#: which would flatten every other curve); the tables keep the values
SCORE_AXIS_FLOOR = -1.0


@dataclass(frozen=True)
class ReportConfig:
    """Report options.

    Attributes:
        reference: the method compared against every other (probability of improvement,
            env-steps ratios); skipped, with a note, if it has no runs.
        thresholds: scores that the env-steps-to-threshold tables look for (one table each).
        reps: bootstrap replications per estimate.
        seed: NumPy seed set before every estimate.
        points: env-step grid points of the curves.
        at_steps: env-step counts at which every method's IQM score is also tabulated
            (equal-budget comparison; a run's score is carried forward from its last
            evaluation at or before the count; runs shorter than the count are left out).
    """

    reference: str = "et"
    thresholds: tuple[float, ...] = (0.5,)
    reps: int = 2000
    seed: int = 0
    points: int = 41
    at_steps: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.reps < 1 or self.points < 2:
            raise ValueError(f"ReportConfig: reps must be >= 1 and points >= 2, got {self}")
        if not self.thresholds or not all(map(math.isfinite, self.thresholds)):
            raise ValueError(
                f"ReportConfig: thresholds must be finite, at least one, got {self.thresholds}"
            )
        if any(steps < 0 for steps in self.at_steps):
            raise ValueError(f"ReportConfig: at_steps must be >= 0, got {self.at_steps}")


@dataclass(frozen=True)
class Run:
    """A finished run: its identity, budget and ``progress.csv``, with a ``score`` column."""

    task: str
    method: str
    seed: int
    env_steps: int
    progress: pd.DataFrame


@dataclass(frozen=True)
class Estimate:
    """Point estimate and 95% CI bounds."""

    point: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.point:.3g} [{self.low:.3g}, {self.high:.3g}]"


@dataclass(frozen=True)
class Curve:
    """IQM curve of one method: ``env_steps`` grid points, point estimates and CI bounds."""

    env_steps: list[float]
    point: list[float]
    low: list[float]
    high: list[float]


@dataclass(frozen=True)
class WallClock:
    """How long the runs of one method on one task took: ``seconds`` per run (seed order,
    ``wall_s`` of its last evaluation) for ``env_steps`` (the largest run's final count)."""

    env_steps: float
    seconds: list[float]


@dataclass
class Report:
    """Everything the report shows (also written as ``report.json``)."""

    root: str
    config: ReportConfig
    notes: list[str] = field(default_factory=list)
    runs: dict[str, dict[str, list[int]]] = field(default_factory=dict)  # task -> method -> seeds
    final_scores: dict[str, dict[str, Estimate]] = field(default_factory=dict)
    final_returns: dict[str, dict[str, Estimate]] = field(default_factory=dict)
    final_metrics: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    aggregate_tasks: list[str] = field(default_factory=list)
    aggregate: dict[str, Estimate] = field(default_factory=dict)
    curves: dict[str, dict[str, Curve]] = field(default_factory=dict)  # task or AGGREGATE
    # threshold -> task or AGGREGATE -> method -> env steps (None: not reached)
    steps_to_threshold: dict[float, dict[str, dict[str, float | None]]] = field(
        default_factory=dict
    )
    # task -> method -> env steps -> IQM score at that budget
    scores_at: dict[str, dict[str, dict[int, Estimate]]] = field(default_factory=dict)
    improvement: dict[str, Estimate] = field(default_factory=dict)  # baseline -> P(ref > it)
    profile_taus: list[float] = field(default_factory=list)
    profiles: dict[str, Curve] = field(default_factory=dict)
    wall_clock: dict[str, dict[str, WallClock]] = field(default_factory=dict)  # task -> method


# ------------------------------------------------------------------------------ loading


def load_runs(root: Path) -> tuple[list[Run], list[str]]:
    """The finished runs under ``root`` and the names of the unfinished ones."""
    runs, unfinished = [], []
    for config_path in sorted(Path(root).glob(f"*/*/seed*/{CONFIG}")):
        run_dir = config_path.parent
        spec = json.loads(config_path.read_text())["spec"]
        name = f"{spec['task']}/{spec['method']}/seed{spec['seed']}"
        if not (run_dir / DONE).exists():
            unfinished.append(name)
            continue
        progress = pd.read_csv(run_dir / "progress.csv", float_precision="round_trip")
        progress = progress.sort_values("env_steps")
        task = get_task(spec["task"])
        progress["score"] = scores(task, progress["eval_return"], progress["eval_success"])
        runs.append(
            Run(
                spec["task"],
                spec["method"],
                int(spec["seed"]),
                int(spec["env_steps"]),
                progress.reset_index(drop=True),
            )
        )
    return runs, unfinished


# ------------------------------------------------------------------------------ statistics


def iqm(values: np.ndarray) -> np.ndarray:
    """``[IQM]`` of a ``(runs, tasks)`` array, the form rliable's estimators want."""
    return np.array([metrics.aggregate_iqm(values)])


def iqm_curve(values: np.ndarray) -> np.ndarray:
    """IQM at every grid point of a ``(runs, tasks, points)`` array, shape ``(points,)``
    (``metrics.aggregate_iqm`` of each point's ``(runs, tasks)`` slice, in one call)."""
    return stats.trim_mean(values.reshape(-1, values.shape[-1]), proportiontocut=0.25, axis=0)


def fraction_above(values: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of the ``(runs, tasks)`` scores above each ``tau``: rliable's score
    distribution (``library.score_distributions``), vectorised."""
    return (values.reshape(-1, 1) > taus.reshape(1, -1)).mean(axis=0)


def improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``[P(X > Y)]`` for ``(runs_x, tasks)`` and ``(runs_y, tasks)`` score arrays."""
    return np.array([metrics.probability_of_improvement(x, y)])


def seeded_interval(
    data: np.ndarray | list[np.ndarray], func: Callable, config: ReportConfig
) -> tuple[np.ndarray, np.ndarray]:
    """``rly.get_interval_estimates`` of one entry right after ``np.random.seed(config.seed)``.

    Returns the point estimates ``(k,)`` and the CI bounds ``(2, k)``.
    """
    # rliable's bootstrap draws from NumPy's legacy global generator: seed that one.
    state = np.random.get_state()  # noqa: NPY002
    try:
        np.random.seed(config.seed)  # noqa: NPY002
        point, interval = rly.get_interval_estimates({"x": data}, func, reps=config.reps)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    return np.asarray(point["x"]), np.asarray(interval["x"])


def _estimate(data, func, config) -> Estimate:
    point, interval = seeded_interval(data, func, config)
    return Estimate(float(point[0]), float(interval[0, 0]), float(interval[1, 0]))


def final_score_matrix(runs: list[Run], method: str, tasks: list[str], column: str = "score"):
    """``(runs, tasks)`` final values of ``column`` for ``method`` over the seeds it has on
    every task of ``tasks``, and those seeds."""
    by_task = {t: {r.seed: r for r in runs if r.method == method and r.task == t} for t in tasks}
    seeds = sorted(set.intersection(*(set(s) for s in by_task.values()))) if tasks else []
    matrix = np.array(
        [[by_task[t][s].progress[column].iloc[-1] for t in tasks] for s in seeds], dtype=np.float64
    ).reshape(len(seeds), len(tasks))
    return matrix, seeds


def carried_forward(run: Run, grid: np.ndarray) -> np.ndarray:
    """The run's score at each grid point: its last evaluation at or before it (nan before
    the first evaluation)."""
    steps = run.progress["env_steps"].to_numpy()
    index = np.searchsorted(steps, grid, side="right") - 1
    values = run.progress["score"].to_numpy()[np.maximum(index, 0)]
    return np.where(index >= 0, values, np.nan)


def _curve(per_task_runs: list[list[Run]], grid: np.ndarray, config: ReportConfig) -> Curve | None:
    """IQM curve over tasks (one list of runs per task, same seeds in the same order)."""
    budget = min(r.progress["env_steps"].iloc[-1] for runs in per_task_runs for r in runs)
    values = np.stack(  # (runs, tasks, points)
        [np.stack([carried_forward(r, grid) for r in runs]) for runs in per_task_runs], axis=1
    )
    keep = (grid <= budget) & np.isfinite(values).all(axis=(0, 1))
    if not keep.any():
        return None
    point, interval = seeded_interval(values[..., keep], iqm_curve, config)
    return Curve(grid[keep].tolist(), point.tolist(), interval[0].tolist(), interval[1].tolist())


def _scores_at(runs: list[Run], config: ReportConfig) -> dict[int, Estimate]:
    """IQM score [CI] of ``runs`` at each of ``config.at_steps`` they all reach."""
    scores = {}
    for steps in config.at_steps:
        if all(r.progress["env_steps"].iloc[-1] >= steps for r in runs):
            values = np.stack([carried_forward(r, np.array([float(steps)])) for r in runs])
            scores[steps] = _estimate(values, iqm, config)
    return scores


def first_reaching(curve: Curve | None, threshold: float) -> float | None:
    """The first env-step count at which ``curve``'s IQM is at least ``threshold``."""
    if curve is None:
        return None
    for steps, value in zip(curve.env_steps, curve.point, strict=True):
        if value >= threshold:
            return steps
    return None


def build_report(root: Path, config: ReportConfig) -> Report:
    """All the numbers of the report of the results root ``root``."""
    runs, unfinished = load_runs(root)
    if not runs:
        raise ValueError(f"{root}: no finished runs (a run directory with a '{DONE}' marker)")
    report = Report(root=str(root), config=config)
    if unfinished:
        report.notes.append(f"{len(unfinished)} unfinished runs left out: {', '.join(unfinished)}")
    tasks = sorted({r.task for r in runs})
    methods = sorted({r.method for r in runs})
    for task in tasks:
        task_runs = [r for r in runs if r.task == task]
        report.runs[task] = {
            m: sorted(r.seed for r in task_runs if r.method == m)
            for m in methods
            if any(r.method == m for r in task_runs)
        }
        report.final_scores[task], report.final_returns[task] = {}, {}
        report.final_metrics[task] = {}
        grid = np.linspace(
            0, max(r.progress["env_steps"].iloc[-1] for r in task_runs), config.points
        )
        report.curves[task] = {}
        for method in report.runs[task]:
            matrix, seeds = final_score_matrix(runs, method, [task])
            report.final_scores[task][method] = _estimate(matrix, iqm, config)
            returns, _ = final_score_matrix(runs, method, [task], "eval_return")
            report.final_returns[task][method] = _estimate(returns, iqm, config)
            report.final_metrics[task][method] = {
                column: float(
                    metrics.aggregate_iqm(final_score_matrix(runs, method, [task], column)[0])
                )
                for column in get_task(task).metric_columns
            }
            method_runs = [
                next(r for r in task_runs if r.method == method and r.seed == s) for s in seeds
            ]
            curve = _curve([method_runs], grid, config)
            if curve is not None:
                report.curves[task][method] = curve
            report.scores_at.setdefault(task, {})[method] = _scores_at(method_runs, config)
            report.wall_clock.setdefault(task, {})[method] = WallClock(
                env_steps=max(float(r.progress["env_steps"].iloc[-1]) for r in method_runs),
                seconds=[float(r.progress["wall_s"].iloc[-1]) for r in method_runs],
            )

    common = [t for t in tasks if set(report.runs[t]) == set(methods)]
    report.aggregate_tasks = [t for t in common if score_kind(get_task(t)) != "raw return"]
    left_out = sorted(set(tasks) - set(report.aggregate_tasks))
    if left_out:
        report.notes.append(
            f"left out of the aggregate (a method lacks them, or raw-return scores): {left_out}"
        )
    _aggregate(report, runs, methods, config)
    _thresholds(report, config)
    _improvement(report, runs, methods, config)
    return report


def _aggregate(report: Report, runs: list[Run], methods: list[str], config: ReportConfig):
    tasks = report.aggregate_tasks
    if not tasks:
        return
    horizon = min(r.progress["env_steps"].iloc[-1] for r in runs if r.task in tasks)
    grid = np.linspace(0, horizon, config.points)
    matrices = {}
    for method in methods:
        matrix, seeds = final_score_matrix(runs, method, tasks)
        if not seeds:
            report.notes.append(f"{method}: no seed present on all aggregate tasks")
            continue
        matrices[method] = matrix
        report.aggregate[method] = _estimate(matrix, iqm, config)
        per_task = [
            [next(r for r in runs if (r.method, r.task, r.seed) == (method, t, s)) for s in seeds]
            for t in tasks
        ]
        curve = _curve(per_task, grid, config)
        if curve is not None:
            report.curves.setdefault(AGGREGATE, {})[method] = curve
    if not matrices:
        return
    everything = np.concatenate([m.ravel() for m in matrices.values()])
    lowest = max(SCORE_AXIS_FLOOR, min(0.0, everything.min()))
    taus = np.linspace(lowest, max(1.0, everything.max()), 51)
    report.profile_taus = taus.tolist()
    for method, matrix in matrices.items():
        point, interval = seeded_interval(matrix, lambda s: fraction_above(s, taus), config)
        report.profiles[method] = Curve(
            taus.tolist(), point.tolist(), interval[0].tolist(), interval[1].tolist()
        )


def _thresholds(report: Report, config: ReportConfig) -> None:
    for threshold in config.thresholds:
        report.steps_to_threshold[threshold] = {
            name: {method: first_reaching(curve, threshold) for method, curve in curves.items()}
            for name, curves in report.curves.items()
        }


def _improvement(report: Report, runs: list[Run], methods: list[str], config: ReportConfig):
    reference, tasks = config.reference, report.aggregate_tasks
    if reference not in methods:
        report.notes.append(
            f"reference method {reference!r} has no finished runs: no probability of "
            "improvement and no env-steps ratios"
        )
        return
    if not tasks:
        return
    x, _ = final_score_matrix(runs, reference, tasks)
    for method in methods:
        if method == reference:
            continue
        y, _ = final_score_matrix(runs, method, tasks)
        if len(x) and len(y):
            report.improvement[method] = _estimate([x, y], improvement, config)


def threshold_ratio(report: Report, threshold: float, name: str, method: str) -> str:
    """``method``'s env steps to ``threshold`` on curve ``name`` divided by the
    reference's, as text."""
    steps = report.steps_to_threshold[threshold][name]
    reference = report.config.reference
    if reference not in steps:
        return "no reference runs"
    ours, theirs = steps[reference], steps.get(method)
    if ours is None:
        return f"n/a ({reference} does not reach it)"
    if ours == 0:
        return f"n/a ({reference} starts above it)"
    if theirs is None:
        horizon = report.curves[name][method].env_steps[-1] if method in report.curves[name] else 0
        return f"> {horizon / ours:.3g} (not reached within {horizon:.0f} steps)"
    return f"{theirs / ours:.3g}"


# ------------------------------------------------------------------------------ output


def write_report(root: Path, out: Path, config: ReportConfig | None = None) -> Path:
    """Build the report of ``root`` and write ``report.md``, ``report.json`` and the PNG
    figures into ``out``; returns the path of ``report.md``."""
    config = ReportConfig() if config is None else config
    report = build_report(Path(root), config)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    methods = sorted({m for per_task in report.runs.values() for m in per_task})
    palette = dict(
        zip(methods, sns.color_palette("colorblind", n_colors=len(methods)), strict=True)
    )
    figures = _figures(report, out, palette)
    text = _markdown(report, figures)
    write_text_atomic(out / REPORT, text)
    write_text_atomic(out / "report.json", json.dumps(asdict(report), indent=2) + "\n")
    return out / REPORT


def _figures(report: Report, out: Path, palette: dict) -> dict[str, str]:
    figures = {}
    for name, curves in report.curves.items():
        if not curves:
            continue
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for method, curve in curves.items():
            ax.plot(curve.env_steps, curve.point, color=palette[method], label=method, lw=2)
            ax.fill_between(
                curve.env_steps, curve.low, curve.high, color=palette[method], alpha=0.2
            )
        for threshold in report.config.thresholds:
            ax.axhline(threshold, color="grey", ls=":", lw=1)
        kind = "normalised score" if name == AGGREGATE else score_kind(get_task(name))
        lowest = min(min(curve.low) for curve in curves.values())
        if kind != "raw return" and lowest < SCORE_AXIS_FLOOR:
            ax.set_ylim(
                bottom=SCORE_AXIS_FLOOR, top=max(1.0, *(max(c.high) for c in curves.values()))
            )
            ax.text(
                0.01, 0.01, f"cut at {SCORE_AXIS_FLOOR:g}", transform=ax.transAxes, color="grey"
            )
        ax.set(
            xlabel="env steps",
            ylabel=f"IQM {kind}",
            title=f"{'all tasks' if name == AGGREGATE else name} (IQM, 95% CI)",
        )
        ax.legend()
        ax.grid(alpha=0.25)
        figures[f"curves_{name}"] = _save(fig, out / f"curves_{name}.png")
    if report.aggregate:
        methods = list(report.aggregate)
        fig, _ = plot_utils.plot_interval_estimates(
            {m: np.array([report.aggregate[m].point]) for m in methods},
            {m: np.array([[report.aggregate[m].low], [report.aggregate[m].high]]) for m in methods},
            metric_names=["IQM"],
            algorithms=methods,
            colors=palette,
            xlabel="normalised score",
        )
        figures["final_iqm"] = _save(fig, out / "final_iqm.png")
    if report.profiles:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        plot_utils.plot_performance_profiles(
            {m: np.array(c.point) for m, c in report.profiles.items()},
            np.array(report.profile_taus),
            performance_profile_cis={
                m: (np.array(c.low), np.array(c.high)) for m, c in report.profiles.items()
            },
            ax=ax,
            colors=palette,
            xlabel=r"normalised score $\tau$",
            ylabel=r"fraction of runs with score $> \tau$",
            labelsize="large",
            ticklabelsize="large",
        )
        ax.legend()
        figures["performance_profile"] = _save(fig, out / "performance_profile.png")
    if report.improvement:
        pairs = {f"{report.config.reference},{m}": e for m, e in report.improvement.items()}
        ax = plot_utils.plot_probability_of_improvement(
            {k: np.array([e.point]) for k, e in pairs.items()},
            {k: np.array([[e.low], [e.high]]) for k, e in pairs.items()},
            figsize=(5, 1 + 0.5 * len(pairs)),
        )
        figures["probability_of_improvement"] = _save(
            ax.figure, out / "probability_of_improvement.png"
        )
    return figures


def _save(fig, path: Path) -> str:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path.name


def _markdown(report: Report, figures: dict[str, str]) -> str:
    config = report.config
    lines = [
        provenance.header("Benchmark report", provenance.command_line("benchmarks")),
        f"Results: `{report.root}`. Statistics: IQM with 95% percentile stratified bootstrap "
        f"CIs (rliable), {config.reps} replications, `np.random.seed({config.seed})` before "
        "each estimate. Final score of a run = score of its last evaluation.",
        "",
    ]
    lines += [f"- note: {note}" for note in report.notes] + [""]
    lines += [
        "## Scores",
        "",
        "| task | score | reference low | reference high | source |",
        "|---|---|---|---|---|",
    ]
    for task in report.runs:
        reference = REFERENCE_RETURNS.get(task)
        low, high, source = (
            (reference.low, reference.high, reference.source) if reference else ("", "", "")
        )
        lines.append(f"| {task} | {score_kind(get_task(task))} | {low} | {high} | {source} |")
    lines += ["", "## Final performance per task", ""]
    for task, per_method in report.final_scores.items():
        columns = list(get_task(task).metric_columns)
        lines += [
            f"### {task}",
            "",
            "| method | seeds | IQM score [95% CI] | IQM return [95% CI] | "
            + " | ".join(f"IQM {c}" for c in columns)
            + " |",
            "|---|---|---|---|" + "---|" * len(columns),
        ]
        for method, estimate in per_method.items():
            values = report.final_metrics[task][method]
            lines.append(
                f"| {method} | {len(report.runs[task][method])} | {estimate} | "
                f"{report.final_returns[task][method]} | "
                + " | ".join(f"{values[c]:.3g}" for c in columns)
                + " |"
            )
        lines.append("")
    if report.aggregate:
        lines += [
            "## Aggregate over tasks",
            "",
            f"Tasks: {', '.join(report.aggregate_tasks)} (normalised scores).",
            "",
            "| method | IQM score [95% CI] |",
            "|---|---|",
        ]
        lines += [f"| {m} | {e} |" for m, e in report.aggregate.items()]
        lines += _images(figures, ["final_iqm"])
    if config.at_steps:
        lines += [
            "## Scores at equal budgets",
            "",
            "IQM score [95% CI] of each method after the same number of env steps (a run's "
            "score carried forward from its last evaluation; blank: the runs are shorter).",
            "",
            "| task | method | " + " | ".join(f"{s:,} steps" for s in config.at_steps) + " |",
            "|---|---|" + "---|" * len(config.at_steps),
        ]
        for task, per_method in report.scores_at.items():
            for method, at in per_method.items():
                cells = [str(at[s]) if s in at else "" for s in config.at_steps]
                lines.append(f"| {task} | {method} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## Sample efficiency",
        "",
        f"IQM score against env steps, on a grid of {config.points} points per task; a "
        "run's score is carried forward from its last evaluation. Normalised scores below "
        f"{SCORE_AXIS_FLOOR:g} are cut at the axis (the tables above have the values).",
        "",
    ]
    lines += _images(figures, [f"curves_{name}" for name in report.curves])
    for threshold, per_curve in report.steps_to_threshold.items():
        lines += [
            f"## Env steps to a score of {threshold:g}",
            "",
            f"First grid point where the IQM curve reaches {threshold:g}; ratio = the "
            f"method's env steps / {config.reference}'s (> x: the method never reaches it, so "
            "x is a lower bound).",
            "",
            f"| curve | method | env steps | ratio to {config.reference} |",
            "|---|---|---|---|",
        ]
        for name, steps in per_curve.items():
            for method, value in steps.items():
                shown = "not reached" if value is None else f"{value:.0f}"
                ratio = (
                    ""
                    if method == config.reference
                    else threshold_ratio(report, threshold, name, method)
                )
                lines.append(f"| {name} | {method} | {shown} | {ratio} |")
        lines.append("")
    if report.improvement:
        lines += [
            f"## Probability of improvement of {config.reference}",
            "",
            f"P({config.reference} > baseline) over {', '.join(report.aggregate_tasks)}, "
            "independent stratified bootstrap CI.",
            "",
            "| baseline | P(improvement) [95% CI] |",
            "|---|---|",
        ]
        lines += [f"| {m} | {e} |" for m, e in report.improvement.items()]
        lines += _images(figures, ["probability_of_improvement"])
    if report.profiles:
        lines += [
            "## Performance profile",
            "",
            "Fraction of runs (over the aggregate tasks) with a final score above tau, for tau "
            f"from min(0, lowest score) but not below {SCORE_AXIS_FLOOR:g}.",
            "",
        ]
        lines += _images(figures, ["performance_profile"])
    lines += _wall_clock_lines(report)
    return "\n".join(lines) + "\n"


def _wall_clock_lines(report: Report) -> list[str]:
    lines = [
        "## Wall clock per run",
        "",
        "Seconds of each run (`wall_s` of its last evaluation: all attempts, evaluations "
        "included) on the machine above; it depends on how many runs shared the machine, "
        "which the results do not record.",
        "",
        "| task | method | runs | env steps per run | median s | min-max s |",
        "|---|---|---|---|---|---|",
    ]
    for task, per_method in report.wall_clock.items():
        for method, clock in per_method.items():
            seconds = clock.seconds
            lines.append(
                f"| {task} | {method} | {len(seconds)} | {clock.env_steps:,.0f} | "
                f"{np.median(seconds):.0f} | {min(seconds):.0f}-{max(seconds):.0f} |"
            )
    return lines


def _images(figures: dict[str, str], names: list[str]) -> list[str]:
    return ["", *(f"![{name}]({figures[name]})" for name in names if name in figures), ""]
