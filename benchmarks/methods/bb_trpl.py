"""``bb-trpl``: :class:`et_agent.bb_trpl.BBTRPL` on the task's episodic id.

The agent runs in :class:`et_agent.loop.Loop` (as ``et`` does) under the harness shell
:func:`benchmarks.methods.episodic_loop.run_in_loop` (schedule and checkpoint there).
Overrides are :class:`BBTRPLConfig` fields (lists for the tuple fields; a table of fields
for the nested ``policy`` / ``trust_region``, e.g.
``--set 'bb-trpl.trust_region={mean_bound=0.01}'``); ``seed`` comes from the run spec.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from benchmarks.methods.episodic_loop import run_in_loop
from benchmarks.spec import Method, Run, RunSpec, checked_overrides
from et_agent.bb_trpl import BBTRPL, BBTRPLConfig
from et_agent.config import with_overrides
from et_agent.policy import NumpyPolicy

_TUNABLE = tuple(f.name for f in dataclasses.fields(BBTRPLConfig) if f.name != "seed")


def config(spec: RunSpec) -> BBTRPLConfig:
    """The run's :class:`BBTRPLConfig`: defaults, the spec's overrides and its seed."""
    overrides = checked_overrides("bb-trpl", dict(spec.overrides), _TUNABLE)
    return with_overrides(BBTRPLConfig(), {**overrides, "seed": spec.seed})


def resolve(spec: RunSpec) -> dict[str, Any]:
    return dataclasses.asdict(config(spec))


def run(run: Run) -> None:
    def build(context_dim: int, weight_dim: int) -> BBTRPL:
        return BBTRPL(context_dim, weight_dim, config(run.spec))

    def mean(agent: BBTRPL) -> NumpyPolicy:
        return NumpyPolicy(lambda context: agent.act(context, deterministic=True))

    run_in_loop(run, build, mean, "BB-TRPL")


METHOD = Method(
    name="bb-trpl",
    summary="BB-TRPL (Otto et al. 2023) on the episodic id",
    resolve=resolve,
    run=run,
)
