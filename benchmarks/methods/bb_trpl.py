"""``bb-trpl``: :class:`et_agent.bb_trpl.BBTRPL` on the task's episodic id.

One iteration uses ``episodes_per_iteration * T`` env steps; the run stops at the first
iteration boundary at or past the budget. Overrides are :class:`BBTRPLConfig` fields (lists
for the tuple fields); ``seed`` comes from the run spec. Checkpoint: ``agent.pt``, the
agent's state dict (exact resume).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from benchmarks.evaluation import Evaluator
from benchmarks.recorder import Recorder
from benchmarks.spec import Method, Run, RunSpec, checked_overrides
from et_agent.bb_trpl import BBTRPL, BBTRPLConfig

_TUNABLE = tuple(f.name for f in dataclasses.fields(BBTRPLConfig) if f.name != "seed")


def config(spec: RunSpec) -> BBTRPLConfig:
    """The run's :class:`BBTRPLConfig`: defaults, the spec's overrides and its seed."""
    overrides = checked_overrides("bb-trpl", dict(spec.overrides), _TUNABLE)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return BBTRPLConfig(**values, seed=spec.seed)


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
        recorder = Recorder(run)
        checkpoint = recorder.restore()
        if checkpoint is not None:
            agent.load_state_dict(torch.load(checkpoint / "agent.pt", weights_only=False))

        def evaluate() -> dict[str, float]:
            return evaluator.episodic(agent.act)

        def save(directory: Path) -> None:
            torch.save(agent.state_dict(), directory / "agent.pt")

        recorder.begin(evaluate)
        steps_per_iteration = agent.config.episodes_per_iteration * task.episode_length
        while not recorder.finished:
            agent.train_iteration(env)
            recorder.reached(recorder.env_steps + steps_per_iteration, evaluate, save)
    finally:
        evaluator.close()
        env.close()


METHOD = Method(
    name="bb-trpl",
    summary="BB-TRPL (Otto et al. 2023) on the episodic id",
    resolve=resolve,
    run=run,
)
