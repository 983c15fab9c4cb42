"""``bb-trpl``: :class:`et_agent.bb_trpl.BBTRPL` on the task's episodic id.

One iteration uses ``episodes_per_iteration * T`` env steps; the run stops at the first
iteration boundary at or past the budget. The agent runs in :class:`et_agent.loop.Loop` (as
``et`` does) and reports through the harness's :class:`~benchmarks.recorder.Recorder` after
every iteration. Overrides are :class:`BBTRPLConfig` fields (lists for the tuple fields; a
table of fields for the nested ``policy`` / ``trust_region``, e.g.
``--set 'bb-trpl.trust_region={mean_bound=0.01}'``); ``seed`` comes from the run spec.
Checkpoint: ``agent.pt``, the loop's state written with ``et_agent.checkpoint.save_checkpoint``
(checksummed, loaded without unpickling: a planted pickle is refused, nothing in it runs).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from benchmarks.evaluation import Evaluator
from benchmarks.recorder import Recorder
from benchmarks.spec import Method, Run, RunSpec, checked_overrides
from et_agent.bb_trpl import BBTRPL, BBTRPLConfig
from et_agent.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from et_agent.config import with_overrides
from et_agent.loop import Collector, Loop
from et_agent.policy import NumpyPolicy

AGENT_FILE = "agent.pt"
_TUNABLE = tuple(f.name for f in dataclasses.fields(BBTRPLConfig) if f.name != "seed")


def config(spec: RunSpec) -> BBTRPLConfig:
    """The run's :class:`BBTRPLConfig`: defaults, the spec's overrides and its seed."""
    overrides = checked_overrides("bb-trpl", dict(spec.overrides), _TUNABLE)
    return with_overrides(BBTRPLConfig(), {**overrides, "seed": spec.seed})


def resolve(spec: RunSpec) -> dict[str, Any]:
    return dataclasses.asdict(config(spec))


def run(run: Run) -> None:
    spec, task = run.spec, run.task
    env = gymnasium.make(task.episodic_id)
    evaluator = Evaluator(task, spec.eval_episodes)
    try:
        agent = BBTRPL(
            int(np.prod(env.observation_space.shape)),
            int(np.prod(env.action_space.shape)),
            config(spec),
        )
        loop = Loop(agent, Collector(env))
        recorder = Recorder(run)
        checkpoint = recorder.restore()
        if checkpoint is not None:
            path = checkpoint / AGENT_FILE
            state = load_checkpoint(path)
            try:
                loop.load_state_dict(state)
            except (KeyError, TypeError, ValueError, RuntimeError) as error:
                raise CheckpointError(f"{path} does not hold a BB-TRPL state: {error}") from error
        mean = NumpyPolicy(lambda context: agent.act(context, deterministic=True))

        def evaluate() -> dict[str, float]:
            return evaluator.episodic(mean)

        def save(directory: Path) -> None:
            save_checkpoint(directory / AGENT_FILE, loop.state_dict())

        steps_per_iteration = agent.config.episodes_per_iteration * task.episode_length

        def after_iteration(loop: Loop) -> None:
            recorder.reached(recorder.env_steps + steps_per_iteration, evaluate, save)

        recorder.begin(evaluate)
        loop.run(lambda loop: recorder.finished, after_iteration)
    finally:
        evaluator.close()
        env.close()


METHOD = Method(
    name="bb-trpl",
    summary="BB-TRPL (Otto et al. 2023) on the episodic id",
    resolve=resolve,
    run=run,
)
