"""Which part of a state-reward world model's return prediction is wrong, term by term.

    python -m benchmarks.tools.state_return_terms RUN_DIR [RUN_DIR ...] [--episodes N]

For an ``et`` run folder trained with ``model.return_head="state-reward"`` (its
``checkpoint/agent.pt``, read only), on the last ``N`` episodes of the run's buffer (default
200: the newest, on-policy data; the model has trained on them, so these are in-sample errors,
unlike ``benchmarks.tools.model_quality``'s held-out ones): each term of the task's state return
(:data:`benchmarks.methods.state_returns.STATE_RETURN_TERMS`) on the recorded states against the
same term on the states the model predicts for those episodes' desired trajectories (mean of
each, the mean error predicted - recorded, MAE; a term of ``model.state_return_excluded`` is
shown too, marked, and left out of the sum), then the state return, the learned
residual against ``R - state_return(recorded states)``, and ``R_hat`` against ``R``, with R².
The model predicts in evaluation mode, as for the policy update. Prints a Markdown table per
run. A term whose mean error is large is where the policy is misled: the predicted states make
it look better (> 0) or worse (< 0) than it is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch import Tensor

from benchmarks.finished_run import read_spec
from benchmarks.methods import et as et_method
from benchmarks.methods.agent_file import AGENT_FILE
from benchmarks.methods.state_returns import STATE_RETURN_TERMS, state_return
from benchmarks.run_files import CHECKPOINT
from benchmarks.spec import RunSpec
from et_agent.buffer import EpisodeBatch
from et_agent.checkpoint import load_checkpoint
from et_agent.closed_pipe import closing_quietly_on_a_closed_pipe
from et_agent.train import build, load_loop_state
from et_agent.world_model import evaluating


def _row(name: str, predicted: Tensor, recorded: Tensor) -> str:
    error = predicted - recorded
    spread = ((recorded - recorded.mean()) ** 2).mean()
    r2 = 1.0 - (error**2).mean() / spread if spread > 0 else float("nan")
    return (
        f"| {name} | {recorded.mean():.2f} | {predicted.mean():.2f} | {error.mean():+.2f} "
        f"| {error.abs().mean():.2f} | {r2:.3f} |"
    )


def term_table(run_dir: Path, episodes: int) -> list[str]:
    """The Markdown lines (module docstring) of one run."""
    raw = read_spec(run_dir)
    spec = RunSpec(
        method=raw["method"],
        task=raw["task"],
        seed=raw["seed"],
        env_steps=raw["env_steps"],
        eval_every=raw["eval_every"],
        eval_episodes=raw["eval_episodes"],
        overrides=tuple(raw.get("overrides", {}).items()),
    )
    if spec.method != "et":
        raise ValueError(f"{run_dir}: a run of {spec.method!r}; this tool reads et runs only")
    config = et_method.config(spec)
    if config.model.return_head != "state-reward":
        raise ValueError(
            f"{run_dir}: its model's return head is {config.model.return_head!r}, "
            'not "state-reward"'
        )
    if config.model.ensemble_size != 1:
        raise ValueError(
            f"{run_dir}: its model is an ensemble of {config.model.ensemble_size}; this tool "
            "reads a single model"
        )
    checkpoint = run_dir / CHECKPOINT / AGENT_FILE
    if not checkpoint.is_file():
        raise ValueError(f"{run_dir}: no checkpoint {checkpoint} (it is not committed with runs)")
    terms = STATE_RETURN_TERMS[spec.task]
    loop, n_iterations = build(config, state_return(spec.task))
    load_loop_state(loop, load_checkpoint(checkpoint), checkpoint, n_iterations)
    agent = loop.agent
    stored = len(agent.buffer)
    batch = EpisodeBatch(*(part[max(0, stored - episodes) :] for part in agent.buffer.all()))
    context, states, returns = batch.context, batch.states, batch.returns
    model = agent.model
    with torch.no_grad(), evaluating(model):
        desired = agent.desired(batch)
        predicted_states = model.state_norm.inverse(model(context, desired).states)
        predicted_return = model.predict_return(context, desired)
        recorded_total = model.state_return_total(context, desired, states)
        predicted_total = model.state_return_total(context, desired, predicted_states)
    recorded_terms, predicted_terms = terms(context, states), terms(context, predicted_states)
    excluded = config.model.state_return_excluded
    residual = predicted_return - predicted_total  # R_hat = state return + residual
    lines = [
        f"{run_dir} ({spec.task}, seed {spec.seed}; checkpoint at {loop.collector.env_steps:,} "
        f"env steps; the newest {len(returns)} of {stored} episodes)",
        "",
        "| term | mean on recorded states | mean on predicted states | mean error | MAE | R² |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    lines += [
        _row(f"{k} (left to the residual)" if k in excluded else k, predicted_terms[k], v)
        for k, v in recorded_terms.items()
    ]
    lines += [
        _row("state return", predicted_total, recorded_total),
        _row("residual (learned)", residual, returns - recorded_total),
        _row("R_hat against R", predicted_return, returns),
        "",
    ]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path, help="et run folders")
    parser.add_argument(
        "--episodes", type=int, default=200, help="newest buffer episodes (default 200)"
    )
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes must be >= 2, got {args.episodes}")
    torch.set_num_threads(1)
    for run_dir in args.runs:
        try:
            print("\n".join(term_table(run_dir, args.episodes)))
        except ValueError as error:
            print(f"state_return_terms: {error}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(closing_quietly_on_a_closed_pipe(main))
