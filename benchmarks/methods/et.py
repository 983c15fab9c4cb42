"""``et``: the Episode Transformer, through its own trainer.

``et_agent.train.train(config, out_dir, resume=True)`` trains (resuming from ``out_dir``'s
checkpoint) with ``config = et_agent.config.preset(episodic_id)`` updated by the run's seed,
budget, evaluation settings and overrides, and writes ``out_dir/progress.csv``. The adapter
runs it in ``<run_dir>/et/`` and copies that CSV into the harness format; the trainer logs
the same ``eval_*`` columns as :mod:`benchmarks.evaluation`, on the same fixed contexts.

Set by the harness: ``seed``, ``env_steps``, ``eval_episodes``, ``eval_every`` (iterations:
``spec.eval_every // (n_collect * T)``, at least 1) and ``threads = 1`` unless overridden
(parallel runs must not oversubscribe the cores). Other ``TrainConfig`` fields:
``--set et.NAME=VALUE``; a nested config takes a table of the fields to change
(``--set 'et.model={d_model=32, n_blocks=1}'``). The harness's time limit does not apply (the
trainer checkpoints on its own schedule).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Any

from benchmarks.recorder import PROGRESS, ProgressLog, progress_columns
from benchmarks.spec import Method, Run, RunSpec, checked_overrides
from benchmarks.tasks import get_task
from et_agent import config as et_config
from et_agent import train as et_train

OUT_DIR = "et"
REQUIRED = ("env_steps", "wall_s", "eval_return", "eval_success")
_SET_BY_HARNESS = ("task", "seed", "env_steps", "eval_episodes")


def config(spec: RunSpec) -> Any:
    """The trainer's config for ``spec`` (module docstring)."""
    task = get_task(spec.task)
    preset = et_config.preset(task.episodic_id)
    tunable = [f.name for f in dataclasses.fields(preset) if f.name not in _SET_BY_HARNESS]
    overrides = checked_overrides("et", dict(spec.overrides), tunable)
    data = et_config.config_to_dict(preset)
    n_collect = overrides.get("n_collect", preset.n_collect)
    data.update(
        seed=spec.seed,
        env_steps=spec.env_steps,
        eval_episodes=spec.eval_episodes,
        eval_every=max(1, spec.eval_every // (n_collect * task.episode_length)),
        threads=1,
    )
    for name, value in overrides.items():
        if isinstance(value, dict) and isinstance(data[name], dict):
            data[name] = {**data[name], **value}
        else:
            data[name] = value
    return et_config.config_from_dict(data)


def resolve(spec: RunSpec) -> dict[str, Any]:
    return dataclasses.asdict(config(spec))


def run(run: Run) -> None:
    spec, run_dir = run.spec, run.directory
    out_dir = run_dir / OUT_DIR
    summary = et_train.train(config(spec), out_dir, resume=True, progress=False)
    if not summary.get("finished", False):
        raise RuntimeError(f"{spec.name}: the ET trainer returned unfinished: {summary}")
    copy_progress(out_dir / PROGRESS, run_dir / PROGRESS, spec)


def copy_progress(source: Path, target: Path, spec: RunSpec) -> None:
    """Rewrite the trainer's ``progress.csv`` ``source`` as the harness's ``target``
    (harness columns the trainer did not log are ``nan``)."""
    with source.open(newline="") as file:
        reader = csv.DictReader(file)
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(
                f"{source}: the ET trainer's progress lacks the columns {missing} "
                f"(has {reader.fieldnames})"
            )
        rows = list(reader)
    log = ProgressLog(target, progress_columns(get_task(spec.task)))
    log.truncate(-1)
    for row in rows:
        log.append(
            {c: float(row[c]) if row.get(c) not in (None, "") else math.nan for c in log.columns}
        )


METHOD = Method(name="et", summary="Episode Transformer (et_agent.train)", resolve=resolve, run=run)
