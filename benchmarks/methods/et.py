"""``et`` and ``et-paper``: the Episode Transformer (:class:`et_agent.agent.EpisodeTransformer`)
in the harness.

``et`` is ``et-train``'s default preset, ``et-paper`` its ``--preset paper`` (the paper's Table
1 exactly; ``et_agent.config.preset``); they are two methods so that their runs have their own
result folders (``<task>/et-paper/seed<k>``). The run builds the agent and collector exactly as
``et-train`` does (``et_agent.train.build``) with ``config =
et_agent.config.preset(episodic_id, preset)`` updated by the run's seed, budget, evaluation
settings and overrides, and drives them with :class:`et_agent.loop.Loop`. Evaluations,
``progress.csv`` and checkpoints go through the harness's
:class:`~benchmarks.recorder.Recorder`, like every other method, at the trainer's own schedule:
after every ``eval_every`` iterations and after the last one (the evaluation is the policy's
mean on the suite's fixed contexts, as in ``et-train``). The checkpoint is ``agent.pt``: the
loop's whole state, written as every harness learner's (``benchmarks.methods.agent_file``:
checksummed, loaded without unpickling) and restored with ``et-train``'s checks
(``et_agent.train.load_loop_state``: a state of another run is refused). Each row also has the
model-quality columns ``et_agent.metrics.QUALITY_COLUMNS``
(``EpisodeTransformer.model_quality``: the model's held-out predictions of the episodes
collected since the last row, and ``model_gap`` on the evaluation episodes), as ``et-train``
writes them. The means of the training statistics since the last row (losses, entropy,
projection counts: ``et_agent.loop.StatsLog``) go to the run's ``log.txt``, one JSON line per
evaluation. Every checkpoint also writes the deployable policy into the run directory,
``policy.safetensors`` + ``policy.json`` as ``et-train`` does, so ``et-eval --policy <run
directory>`` evaluates it (it is never read back by the harness).

Set by the harness: ``seed``, ``env_steps``, ``eval_episodes``, ``eval_every`` (iterations:
``spec.eval_every // (n_collect * T)``, at least 1) and ``threads = 1`` unless overridden
(parallel runs must not oversubscribe the cores). Other ``TrainConfig`` fields:
``--set et.NAME=VALUE``; a nested config takes a table of the fields to change
(``--set 'et.model={d_model=32, n_blocks=1}'``). ``--set et.mp=prodmp`` trains and evaluates on
the ProDMP variant of the episodic id (checked as every episodic method's:
:mod:`benchmarks.methods.episodic_env`); the resolved config records ``mp``, ``imagination``
(``--set 'et.imagination={mean_weight=0.5}'``) and ``n_policy_updates`` only when they are set,
and ``model.return_head`` / ``model.state_return_excluded`` only when they are not the paper's
``"learned"`` / none.
``--set 'et.model={return_head="state-reward"}'`` gives the world model the task's return as a
function of its predicted states (:mod:`benchmarks.methods.state_returns`; refused on a task
without one).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import torch

from benchmarks.evaluation import Evaluator
from benchmarks.methods import agent_file
from benchmarks.methods.episodic_env import env_options
from benchmarks.methods.state_returns import state_return
from benchmarks.recorder import Recorder
from benchmarks.spec import Method, Run, RunSpec, checked_overrides
from benchmarks.tasks import get_task
from et_agent import config as et_config
from et_agent.deploy import save_policy
from et_agent.loop import EpisodeRecorder, Loop
from et_agent.metrics import QUALITY_COLUMNS
from et_agent.policy import NumpyPolicy
from et_agent.train import budget, build, load_loop_state

_SET_BY_HARNESS = ("task", "seed", "env_steps", "eval_episodes")


def config(spec: RunSpec, preset_name: et_config.Preset = "default") -> et_config.TrainConfig:
    """The trainer's config for ``spec`` from the preset ``preset_name`` (module docstring);
    ``ConfigError`` (a ``ValueError``) for a budget of no more episodes than the seed phase."""
    task = get_task(spec.task)
    preset = et_config.preset(task.episodic_id, preset_name)
    tunable = [f.name for f in dataclasses.fields(preset) if f.name not in _SET_BY_HARNESS]
    overrides = checked_overrides(spec.method, dict(spec.overrides), tunable)
    env_options(spec.method, overrides)  # TrainConfig.mp, checked as every episodic method's
    n_collect = overrides.get("n_collect", preset.n_collect)
    harness = dict(
        seed=spec.seed,
        env_steps=spec.env_steps,
        eval_episodes=spec.eval_episodes,
        eval_every=max(1, spec.eval_every // (n_collect * task.episode_length)),
        threads=1,
    )
    run_config = et_config.with_overrides(preset, {**harness, **overrides})
    budget(run_config, task.episode_length)  # a budget too small is refused before any run
    _state_return(run_config, task.name)  # so is a state-reward head on a task without one
    return run_config


def _state_return(run_config: et_config.TrainConfig, task: str):
    """The task's state-return function if the model's return head reads one, else None."""
    if run_config.model.return_head == "state-reward":
        return state_return(task)
    return None


#: ``TrainConfig`` fields added after runs were made with the harness: recorded in the
#: resolved config only when the run sets them, so that those runs still resume and report.
_RECORDED_WHEN_SET = ("mp", "imagination", "n_policy_updates")
#: ``WorldModelConfig`` fields added after runs were made, recorded only when not at their
#: default (the paper's): ``(name, default as JSON)``.
_MODEL_FIELDS_RECORDED_WHEN_SET = (("return_head", "learned"), ("state_return_excluded", ()))


def resolve(spec: RunSpec, preset_name: et_config.Preset = "default") -> dict[str, Any]:
    resolved = dataclasses.asdict(config(spec, preset_name))
    overrides = dict(spec.overrides)
    for name in _RECORDED_WHEN_SET:
        if name not in overrides:
            del resolved[name]
    for name, default in _MODEL_FIELDS_RECORDED_WHEN_SET:
        if resolved["model"][name] == default:  # as before the field existed
            del resolved["model"][name]
    return resolved


def run(run: Run, preset_name: et_config.Preset = "default") -> None:
    spec = run.spec
    run_config = config(spec, preset_name)
    torch.set_num_threads(run_config.threads)
    loop, n_iterations = build(run_config, _state_return(run_config, run.task.name))
    recording: list[EpisodeRecorder] = []

    def record(env):
        recording.append(EpisodeRecorder(env))
        return recording[-1]

    evaluator = Evaluator(
        run.task, spec.eval_episodes, env_kwargs={"mp": run_config.mp}, wrap_episodic=record
    )
    try:
        recorder = Recorder(run, extra_columns=QUALITY_COLUMNS)
        agent_file.restore(
            recorder,
            loop,
            "Episode Transformer",
            lambda: loop.collector.env_steps,
            load=lambda state, path: load_loop_state(loop, state, path, n_iterations),
        )
        mean = NumpyPolicy(lambda context: loop.agent.act(context, deterministic=True))

        def evaluate() -> dict[str, float]:
            summary = evaluator.episodic(mean)
            # the loop keeps every update's statistics until read: drain them here, or they
            # grow for the whole run (and into every checkpoint)
            training = loop.log.means()
            if training:  # none before the first update
                steps = loop.collector.env_steps
                print(f"training statistics at {steps} env steps: {json.dumps(training)}")
            return {**summary, **loop.agent.model_quality(recording[0].take())}

        def save(directory: Path) -> None:
            agent_file.save(directory, loop)
            # for users, as et-train writes it: et-eval --policy <run directory>
            save_policy(run.directory, loop.agent.policy, run_config.task, run_config.mp)

        def after_iteration(loop: Loop) -> None:
            if loop.iteration % run_config.eval_every == 0 or loop.iteration == n_iterations:
                recorder.reached(loop.collector.env_steps, evaluate, save)

        recorder.begin(evaluate)
        loop.run(lambda loop: loop.iteration >= n_iterations, after_iteration)
    finally:
        evaluator.close()
        loop.collector.env.close()


METHOD = Method(name="et", resolve=resolve, run=run)
PAPER_METHOD = Method(
    name="et-paper",
    resolve=functools.partial(resolve, preset_name="paper"),
    run=functools.partial(run, preset_name="paper"),
)
