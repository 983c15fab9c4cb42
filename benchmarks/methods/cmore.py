"""``cmore``: :class:`benchmarks.baselines.cmore.CMORE` (Tangkaratt et al., 2017) on the
task's episodic id.

One iteration uses ``episodes_per_iteration * T`` env steps; the run stops at the first
iteration boundary at or past the budget. Overrides are :class:`CMOREConfig` fields; ``seed``
comes from the run spec. Hyperparameters and their sources: ``benchmarks.baselines.cmore``.
Checkpoint: ``agent.pt`` (``et_agent.checkpoint.save_checkpoint``), the learner's state
(exact resume).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from benchmarks.baselines.cmore import CMORE, CMOREConfig
from benchmarks.evaluation import Evaluator
from benchmarks.recorder import Recorder
from benchmarks.spec import Method, RunSpec, checked_overrides
from benchmarks.tasks import get_task
from et_agent.checkpoint import load_checkpoint, save_checkpoint

_TUNABLE = tuple(f.name for f in dataclasses.fields(CMOREConfig) if f.name != "seed")
CHECKPOINT = "agent.pt"


def config(spec: RunSpec) -> CMOREConfig:
    """The run's :class:`CMOREConfig`: defaults, the spec's overrides and its seed."""
    return CMOREConfig(**checked_overrides("cmore", dict(spec.overrides), _TUNABLE), seed=spec.seed)


def resolve(spec: RunSpec) -> dict[str, Any]:
    return dataclasses.asdict(config(spec))


def run(spec: RunSpec, run_dir: Path) -> None:
    task = get_task(spec.task)
    env = gymnasium.make(task.episodic_id)
    evaluator = Evaluator(task, spec.eval_episodes)
    try:
        agent = CMORE(
            int(np.prod(env.observation_space.shape)),
            int(np.prod(env.action_space.shape)),
            config(spec),
        )
        recorder = Recorder(spec, run_dir)
        checkpoint = recorder.restore()
        if checkpoint is not None:
            agent.load_state_dict(load_checkpoint(checkpoint / CHECKPOINT))

        def evaluate() -> dict[str, float]:
            return evaluator.episodic(agent.act)

        def save(directory: Path) -> None:
            save_checkpoint(directory / CHECKPOINT, agent.state_dict())

        recorder.begin(evaluate)
        steps_per_iteration = agent.config.episodes_per_iteration * task.episode_length
        while not recorder.finished:
            agent.train_iteration(env)
            recorder.reached(recorder.env_steps + steps_per_iteration, evaluate, save)
    finally:
        evaluator.close()
        env.close()


METHOD = Method(
    name="cmore",
    summary="C-MORE (Tangkaratt et al. 2017) on the episodic id",
    resolve=resolve,
    run=run,
)
