"""``et-train``'s shell: Algorithm 1 (:mod:`et_agent.agent`) run in a run directory.

:func:`train` builds an :class:`~et_agent.agent.EpisodeTransformer` and a
:class:`~et_agent.loop.Collector` (or restores both from the run's checkpoint) and runs them in
a :class:`~et_agent.loop.Loop`:

1. ``n_seed`` episodes with the initial policy, then ``n_pretrain`` model updates;
2. per iteration: ``n_collect`` episodes with the current policy, then ``n_updates`` times a
   model update and a policy update on one batch sampled uniformly from all episodes, each
   followed by the EMA update of the old policy;
3. every ``eval_every`` iterations an evaluation with the policy's mean on fixed contexts,
   logged to ``progress.csv``; every ``checkpoint_every`` iterations an atomic checkpoint.

``config.device`` picks where the agent computes (:mod:`et_agent.device`); a checkpoint resumes
on any device. The run directory holds ``config.json``, ``progress.csv``, ``checkpoint.pt``, the
deployable ``policy.safetensors`` + ``policy.json``, ``summary.json`` and
``learning_curve.png`` (:mod:`et_agent.plots`), and while a run trains its lock ``.lock`` (one
writer per directory, as in the benchmark harness: a second ``train`` on it raises
:class:`RunInUse`). The rows of ``progress.csv`` also go to TensorBoard and Weights & Biases
where asked (:mod:`et_agent.scalar_log`). A run resumes
from its checkpoint bitwise on CPU: every random number comes from one torch generator and the
env's own generator, both saved with the rest of the state.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import time
from pathlib import Path
from typing import Any

import gymnasium
import torch
from tqdm.auto import tqdm

from et_agent import strict_json
from et_agent.agent import EpisodeTransformer
from et_agent.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from et_agent.config import (
    ConfigError,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    iterations_of,
)
from et_agent.deploy import save_policy
from et_agent.loop import Collector, EpisodeRecorder, Loop, TrainingDiverged
from et_agent.plots import plot_learning_curve
from et_agent.policy import NumpyPolicy
from et_agent.run_folder import RunInUse, locked, write_text_atomic
from et_agent.scalar_log import WandbOptions, open_sinks
from et_agent.world_model import StateReturn
from et_envs.evaluation import evaluate_episodic, evaluation_contexts

__all__ = ["RunInUse", "TrainingDiverged", "budget", "build", "train"]

CHECKPOINT, PROGRESS, SUMMARY = "checkpoint.pt", "progress.csv", "summary.json"


def budget(config: TrainConfig, episode_length: int) -> tuple[int, int]:
    """``(episodes, iterations)`` of a run: ``env_steps // T`` episodes, of which ``n_seed``
    seed the buffer and the rest are collected ``n_collect`` per iteration.

    Raises:
        ConfigError: the budget does not exceed the seed phase.
    """
    episodes = config.env_steps // episode_length
    if episodes <= config.n_seed:
        raise ConfigError(
            f"env_steps={config.env_steps} gives {episodes} episodes of {episode_length} "
            f"steps, not more than n_seed={config.n_seed}: raise env_steps above "
            f"{(config.n_seed + 1) * episode_length} or lower n_seed"
        )
    return episodes, iterations_of(config, episodes)


def build(config: TrainConfig, state_return: StateReturn | None = None) -> tuple[Loop, int]:
    """The agent and collector of a fresh run of ``config`` in a loop, and its iteration count.

    ``state_return``: the task's return on the recorded states, which
    ``model.return_head="state-reward"`` needs (:class:`~et_agent.agent.EpisodeTransformer`).

    Raises:
        ConfigError: the budget does not exceed the seed phase, or ``"state-reward"`` is asked
            for without a ``state_return`` (this package does not know the tasks' rewards).
    """
    if config.model.return_head == "state-reward" and state_return is None:
        raise ConfigError(
            'model.return_head="state-reward" needs the task\'s return as a function of the '
            "recorded states, which this package does not know: train it with the harness "
            "(python -m benchmarks run --methods et), whose benchmarks.methods.state_returns "
            "has it for the suite's tasks, or pass state_return to et_agent.train.train"
        )
    env = gymnasium.make(config.task, mp=config.mp)
    episodes, iterations = budget(config, env.unwrapped.mp.T)
    collector = Collector(env, seed=config.seed)
    agent = EpisodeTransformer(config, env, capacity=episodes, state_return=state_return)
    return Loop(agent, collector), iterations


def load_loop_state(loop: Loop, state: dict[str, Any], path: Path, n_iterations: int) -> None:
    """Restore ``loop`` from a checkpoint ``state`` read from ``path``.

    Raises:
        CheckpointError: the state lacks a part, has parts of the wrong shape, or claims more
            iterations than the run has.
    """
    try:
        loop.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise CheckpointError(
            f"{path} does not hold a complete Episode Transformer state ({type(error).__name__}: "
            f"{error}); delete it to start the run afresh"
        ) from error
    if not 0 <= loop.iteration <= n_iterations:
        raise CheckpointError(
            f"{path} claims {loop.iteration} iterations done, but this run has "
            f"{n_iterations}; it belongs to another run: delete it to start afresh"
        )


class _Run:
    """The run directory's rows, checkpoint and clock around one loop."""

    def __init__(self, config: TrainConfig, out_dir: Path, loop: Loop, n_iterations: int):
        self.config, self.out_dir, self.loop = config, out_dir, loop
        self.n_iterations = n_iterations
        self.eval_env = EpisodeRecorder(gymnasium.make(config.task, mp=config.mp))
        self.eval_contexts = evaluation_contexts(config.task, config.eval_episodes)
        self.rows: list[dict[str, float]] = []
        self.wall_s = 0.0
        self.clock = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return self.wall_s + time.perf_counter() - self.clock

    def evaluate(self) -> dict[str, float]:
        """Mean-action episodes on the fixed evaluation contexts (see et_envs.evaluation)."""
        agent = self.loop.agent
        mean = NumpyPolicy(lambda context: agent.act(context, deterministic=True))
        return evaluate_episodic(self.eval_env, mean, self.eval_contexts)

    def log(self) -> dict[str, float]:
        """Evaluate, append one row to the log (averages of the updates since the last row,
        and the model's quality on the episodes since then: ``agent.model_quality``)."""
        evaluation = self.evaluate()
        quality = self.loop.agent.model_quality(self.eval_env.take())
        row = {
            "iteration": self.loop.iteration,
            "episodes": len(self.loop.agent.buffer),
            "env_steps": self.loop.collector.env_steps,
            "wall_s": self.elapsed,
            "eval_return": evaluation.pop("return"),
            "eval_success": evaluation.pop("success"),
            **{f"eval_{key}": value for key, value in evaluation.items()},
            **self.loop.log.means(),
            **quality,
        }
        self.rows.append(row)
        _write_csv(self.out_dir / PROGRESS, self.rows)
        return row

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": json.dumps(config_to_dict(self.config)),
            "wall_s": self.elapsed,
            "rows": json.dumps(self.rows),
            **self.loop.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any], path: Path) -> None:
        try:
            saved = config_from_dict(json.loads(state["config"]))
            wall_s, rows = float(state["wall_s"]), json.loads(state["rows"])
        except (KeyError, TypeError, ValueError) as error:
            raise CheckpointError(
                f"{path} does not hold a readable run state ({type(error).__name__}: {error}); "
                "delete it to start the run afresh"
            ) from error
        if dataclasses.replace(saved, device=self.config.device) != self.config:
            raise CheckpointError(
                "the checkpoint was written by a run with a different configuration; "
                "resume with the same options or start a new --out directory"
            )
        if not isinstance(rows, list):
            raise CheckpointError(f"{path}: its rows are not a list of log rows")
        load_loop_state(self.loop, state, path, self.n_iterations)
        self.wall_s, self.rows = wall_s, rows

    def checkpoint(self) -> None:
        save_checkpoint(self.out_dir / CHECKPOINT, self.state_dict())
        save_policy(self.out_dir, self.loop.agent.policy, self.config.task, self.config.mp)


def train(
    config: TrainConfig,
    out_dir: Path | str,
    *,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool = True,
    wandb: WandbOptions | None = None,
    state_return: StateReturn | None = None,
) -> dict[str, Any]:
    """Train the Episode Transformer; returns the summary (also written to ``summary.json``).

    Args:
        config: see :class:`TrainConfig` (``et_agent.config.preset(task)`` for Table 1).
        out_dir: run directory; created if missing.
        resume: continue from ``out_dir/checkpoint.pt`` (an error if it holds a different config).
            Without ``resume`` an existing checkpoint is an error, so nothing is overwritten.
        stop_after: return (with a checkpoint) after this many iterations in this call.
        progress: show a progress bar.
        wandb: also log to Weights & Biases (:mod:`et_agent.scalar_log`); ``None``: not.
        state_return: the task's return on the recorded states, for
            ``config.model.return_head == "state-reward"`` (see :func:`build`); pass the same
            function again when resuming.

    Raises:
        TrainingDiverged: a loss became NaN/inf; the last good checkpoint stays in ``out_dir``.
        CheckpointError: the checkpoint is missing, corrupt or from another configuration.
        RunInUse: another process trains in ``out_dir`` now (it holds ``out_dir/.lock``,
            :func:`et_agent.run_folder.locked`); nothing is written.
        NotARegularFile: a file of the run in ``out_dir`` is a link or not a regular file.
        LoggerUnavailable: TensorBoard or W&B logging was asked for and is not installed.
    """
    out_dir = Path(out_dir)
    torch.set_num_threads(config.threads)
    # a refused budget (or a missing state_return) leaves no out_dir behind
    loop, n_iterations = build(config, state_return)
    out_dir.mkdir(parents=True, exist_ok=True)
    with locked(out_dir):
        return _train_locked(
            config, out_dir, loop, n_iterations, resume, stop_after, progress, wandb
        )


def _train_locked(
    config: TrainConfig,
    out_dir: Path,
    loop: Loop,
    n_iterations: int,
    resume: bool,
    stop_after: int | None,
    progress: bool,
    wandb: WandbOptions | None,
) -> dict[str, Any]:
    """:func:`train` of the built ``loop`` under ``out_dir``'s lock."""
    checkpoint_path = out_dir / CHECKPOINT
    if checkpoint_path.exists() and not resume:
        raise CheckpointError(
            f"{checkpoint_path} exists: pass resume=True (--resume) to continue that run, "
            "or choose another output directory"
        )
    run = _Run(config, out_dir, loop, n_iterations)
    if resume and checkpoint_path.exists():
        run.load_state_dict(load_checkpoint(checkpoint_path), checkpoint_path)
    _write_json(out_dir / "config.json", config_to_dict(config))
    sinks = open_sinks(out_dir, config.tensorboard, wandb, config_to_dict(config))
    run.clock = time.perf_counter()  # the clock of this call
    bar = _Progress(
        config.task.removeprefix("ET/"),
        loop.agent.buffer.capacity * loop.agent.episode_length,
        progress,
    )
    loop.collector.after_episode = lambda collector: bar.update(collector.env_steps)

    def log_and_report() -> None:
        row = run.log()
        bar.postfix(f"ret={row['eval_return']:.3g}")
        for sink in sinks:
            sink.log(row, row["env_steps"])

    def after_start(loop: Loop) -> None:
        bar.phase("training", loop.collector.env_steps)
        run.checkpoint()

    done_before = loop.iteration

    def after_iteration(loop: Loop) -> None:
        bar.update(loop.collector.env_steps)
        finished = loop.iteration == n_iterations
        if loop.iteration % config.eval_every == 0 or finished:
            log_and_report()
        stopping = stop_after is not None and loop.iteration - done_before == stop_after
        if loop.iteration % config.checkpoint_every == 0 or finished or stopping:
            run.checkpoint()

    def until(loop: Loop) -> bool:
        stopped = stop_after is not None and loop.iteration - done_before >= stop_after
        return loop.iteration >= n_iterations or stopped

    if loop.started:
        bar.phase("training", loop.collector.env_steps)
    else:
        log_and_report()  # the initial policy
        note = f"{config.n_seed} episodes, then {config.n_pretrain} model updates"
        bar.phase("seed phase", 0, note)
    try:
        loop.run(until, after_iteration, after_start)
    except TrainingDiverged as error:
        raise TrainingDiverged(
            f"{error} at iteration {loop.iteration}; training stopped, the last good "
            f"checkpoint is {checkpoint_path} (resume from it with a lower learning rate, or "
            "report the config)"
        ) from None
    finally:
        bar.close()
        for sink in sinks:
            sink.close()
    summary = _summary(run)
    _write_json(out_dir / SUMMARY, summary)
    if run.rows:
        plot_learning_curve(run.rows, out_dir / "learning_curve.png", config.task)
    return summary


class _Progress:
    """The run's progress bar in env steps, one tqdm bar per phase ("seed phase", then
    "training"): tqdm leaves a bar's ``initial`` steps out of its rate, so the training bar's
    rate and time left come from training alone, not from the faster seed phase."""

    def __init__(self, task: str, total: int, enabled: bool) -> None:
        self.task, self.total, self.enabled = task, total, enabled
        self.bar: tqdm | None = None

    def phase(self, name: str, steps_done: int, note: str | None = None) -> None:
        """Start the bar of phase ``name`` at ``steps_done`` env steps, ``note`` beside it."""
        self.close()
        self.bar = tqdm(
            postfix=note,
            total=self.total,
            initial=steps_done,
            unit="step",
            disable=not self.enabled,
            desc=f"{self.task} {name}",
            dynamic_ncols=True,
            smoothing=0,  # the phase's mean rate: evaluations make single iterations uneven
        )

    def update(self, steps_done: int) -> None:
        if self.bar is not None:
            self.bar.update(steps_done - self.bar.n)

    def postfix(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _summary(run: _Run) -> dict[str, Any]:
    first, last = run.rows[0], run.rows[-1]
    keys = [k for k in last if k.startswith("eval_")]
    return {
        "task": run.config.task,
        "seed": run.config.seed,
        "finished": run.loop.iteration == run.n_iterations,
        "iterations": run.loop.iteration,
        "env_steps": run.loop.collector.env_steps,
        "wall_s": last["wall_s"],
        "initial": {k: first[k] for k in keys if k in first},
        "final": {k: last[k] for k in keys},
    }


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buffer.getvalue())


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Strict JSON: a value that does not exist (NaN, e.g. no success criterion) is null."""
    write_text_atomic(path, strict_json.dumps(data, indent=2, sort_keys=True) + "\n")
