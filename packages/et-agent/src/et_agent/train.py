"""Algorithm 1 of the paper: model learning, imagination policy learning, environment collection.

Read top to bottom: :func:`train` builds a :class:`Trainer` (or restores one from its
checkpoint) and runs

1. ``n_seed`` episodes with the initial policy, then ``n_pretrain`` model updates;
2. per iteration: ``n_collect`` episodes with the current policy, then ``n_updates`` times a
   model update and a policy update on one batch sampled uniformly from all episodes (the
   policy update uses the batch's contexts, as in the pseudocode), each followed by the EMA
   update of the old policy;
3. every ``eval_every`` iterations an evaluation with the policy's mean on fixed contexts,
   logged to ``progress.csv``; every ``checkpoint_every`` iterations an atomic checkpoint.

The run directory holds ``config.json``, ``progress.csv``, ``checkpoint.pt``, the deployable
``policy.safetensors`` + ``policy.json``, ``summary.json`` and ``learning_curve.png``. A run
resumes from its checkpoint bitwise on CPU: every random number comes from one torch generator
and the env's own generator, both saved with the rest of the state.

The trainer sees the task only through the episodic env's interface (contexts, MP weights,
returns, recorded states, ``info``): it knows nothing about MuJoCo.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from tqdm.auto import tqdm

from et_agent.buffer import EpisodeBatch, EpisodeBuffer
from et_agent.checkpoint import (
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    write_text_atomic,
)
from et_agent.config import TrainConfig, config_from_dict, config_to_dict
from et_agent.deploy import save_policy
from et_agent.imagination import policy_loss
from et_agent.movement import TorchProMP
from et_agent.plots import plot_learning_curve
from et_agent.policy import GaussianPolicy
from et_agent.trust_region import EMAPolicy
from et_agent.world_model import ModelBatch, WorldModel, fit_step
from et_envs.evaluation import evaluate_episodic, evaluation_contexts

CHECKPOINT, PROGRESS, SUMMARY = "checkpoint.pt", "progress.csv", "summary.json"


class TrainingDiverged(RuntimeError):
    """A loss became NaN or inf; the last good checkpoint is kept."""


class Trainer:
    """The state of one run and the three operations of Algorithm 1 on it.

    Args:
        config: the run's configuration.
        out_dir: the run directory.
    """

    def __init__(self, config: TrainConfig, out_dir: Path) -> None:
        self.config = config
        self.out_dir = Path(out_dir)
        torch.manual_seed(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed)

        self.env = gymnasium.make(config.task)
        self.env.reset(seed=config.seed)
        self.eval_env = gymnasium.make(config.task)
        self.eval_contexts = evaluation_contexts(config.task, config.eval_episodes)
        episodic = self.env.unwrapped
        self.promp = TorchProMP(episodic.promp)
        context_dim = self.env.observation_space.shape[0]
        weight_dim = self.env.action_space.shape[0]
        horizon = episodic.promp.T
        self.horizon = horizon
        self.state_dim = episodic.state_dim
        self.total_episodes = config.env_steps // horizon
        if self.total_episodes <= config.n_seed:
            raise ValueError(
                f"env_steps={config.env_steps} gives {self.total_episodes} episodes of {horizon} "
                f"steps, not more than n_seed={config.n_seed}: raise env_steps above "
                f"{(config.n_seed + 1) * horizon} or lower n_seed"
            )
        self.n_iterations = (self.total_episodes - config.n_seed) // config.n_collect

        self.policy = GaussianPolicy(context_dim, weight_dim, config.policy)
        self.old_policy = EMAPolicy(self.policy, config.ema_decay)
        self.model = WorldModel(
            context_dim, horizon, 2 * self.promp.dof, self.state_dim, config.model
        )
        self.policy_optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.policy_lr)
        self.model_optimizer = torch.optim.Adam(self.model.parameters(), lr=config.model_lr)
        self.buffer = EpisodeBuffer(
            self.total_episodes, context_dim, weight_dim, self.promp.dof, horizon, self.state_dim
        )
        self.iteration = 0  # iterations completed (0 until the seed phase is done)
        self.env_steps = 0
        self.wall_s = 0.0
        self.rows: list[dict[str, float]] = []
        self._running: dict[str, list[float]] = {}

    # ------------------------------------------------------------------ environment

    def collect(self, n_episodes: int) -> None:
        """Run ``n_episodes`` with weights sampled from the current policy; store them."""
        for _ in range(n_episodes):
            context, _ = self.env.reset()
            with torch.no_grad():
                dist = self.policy(torch.as_tensor(context, dtype=torch.float32).unsqueeze(0))
                weights = dist.rsample(generator=self.generator)[0].double().numpy()
            _, episode_return, _, _, info = self.env.step(weights)
            self.buffer.add(
                context, weights, info["initial_position"], info["states"], episode_return
            )
            self.env_steps += int(info["n_steps"])

    def evaluate(self) -> dict[str, float]:
        """Mean-action episodes on the fixed evaluation contexts (see et_envs.evaluation)."""

        def mean_weights(context: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                c = torch.as_tensor(context, dtype=torch.float32).unsqueeze(0)
                return self.policy.mean_action(c)[0].double().numpy()

        return evaluate_episodic(self.eval_env, mean_weights, self.eval_contexts)

    # ------------------------------------------------------------------ learning

    def desired(self, batch: EpisodeBatch) -> torch.Tensor:
        """Desired trajectories ``(B, T, 2 dof)`` of a batch, recomputed from its weights."""
        return self.promp(batch.weights, batch.q0)

    def fit_normalisers(self) -> None:
        data = self.buffer.all()
        with torch.no_grad():
            self.model.fit_normalisers(data.context, self.desired(data), data.states, data.returns)

    def update_model(self, batch: EpisodeBatch) -> None:
        with torch.no_grad():
            desired = self.desired(batch)
        states = batch.states if self.config.model.predict_states else None
        stats = fit_step(
            self.model,
            self.model_optimizer,
            ModelBatch(batch.context, desired, states, batch.returns),
        )
        self._record({f"model_{k}" if k != "loss" else "model_loss": v for k, v in stats.items()})

    def update_policy(self, batch: EpisodeBatch) -> None:
        """One imagined update (Eq. 6) of theta only, then the EMA update of the old policy."""
        config = self.config

        def predict_normalised_return(context, desired):
            return self.model.return_norm(self.model.predict_return(context, desired))

        self.model.requires_grad_(False)
        try:
            loss, stats = policy_loss(
                self.policy,
                self.old_policy,
                predict_normalised_return,
                self.promp,
                batch.context,
                batch.q0,
                update=config.policy_update,
                trust_region=config.trust_region if config.use_trust_region else None,
                entropy_bonus=config.entropy_bonus,
                generator=self.generator,
            )
            self._check_finite("policy loss", loss)
            self.policy_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.policy_optimizer.step()
        finally:
            self.model.requires_grad_(True)
        self.old_policy.update(self.policy)
        self._record({"policy_loss": loss.item(), **stats})

    def _record(self, stats: dict[str, float]) -> None:
        for key, value in stats.items():
            if not math.isfinite(value) and key.endswith("loss"):
                raise TrainingDiverged(f"{key} is {value} at iteration {self.iteration}")
            self._running.setdefault(key, []).append(value)

    def _check_finite(self, what: str, value: torch.Tensor) -> None:
        if not torch.isfinite(value).all():
            raise TrainingDiverged(f"{what} is {float(value)} at iteration {self.iteration}")

    # ------------------------------------------------------------------ bookkeeping

    def log(self, started: float) -> dict[str, float]:
        """Evaluate, append one row to the log (averages of the updates since the last row)."""
        evaluation = self.evaluate()
        row = {
            "iteration": self.iteration,
            "episodes": len(self.buffer),
            "env_steps": self.env_steps,
            "wall_s": self.wall_s + time.perf_counter() - started,
            "eval_return": evaluation.pop("return"),
            "eval_success": evaluation.pop("success"),
            **{f"eval_{key}": value for key, value in evaluation.items()},
            **{key: float(np.mean(values)) for key, values in self._running.items()},
        }
        self._running = {}
        self.rows.append(row)
        _write_csv(self.out_dir / PROGRESS, self.rows)
        return row

    def state_dict(self, started: float) -> dict[str, Any]:
        return {
            "config": json.dumps(config_to_dict(self.config)),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s + time.perf_counter() - started,
            "rows": json.dumps(self.rows),
            "running": json.dumps(self._running),
            "policy": self.policy.state_dict(),
            "old_policy": self.old_policy.state_dict(),
            "model": self.model.state_dict(),
            "policy_optimizer": self.policy_optimizer.state_dict(),
            "model_optimizer": self.model_optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "torch_generator": self.generator.get_state(),
            "env_generator": json.dumps(self.env.unwrapped.np_random.bit_generator.state),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        saved = config_from_dict(json.loads(state["config"]))
        if saved != self.config:
            raise CheckpointError(
                "the checkpoint was written by a run with a different configuration; "
                "resume with the same options or start a new --out directory"
            )
        self.iteration = int(state["iteration"])
        self.env_steps = int(state["env_steps"])
        self.wall_s = float(state["wall_s"])
        self.rows = json.loads(state["rows"])
        self._running = json.loads(state["running"])
        self.policy.load_state_dict(state["policy"])
        self.old_policy.load_state_dict(state["old_policy"])
        self.model.load_state_dict(state["model"])
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        self.model_optimizer.load_state_dict(state["model_optimizer"])
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["torch_generator"])
        self.env.unwrapped.np_random.bit_generator.state = json.loads(state["env_generator"])

    def checkpoint(self, started: float) -> None:
        save_checkpoint(self.out_dir / CHECKPOINT, self.state_dict(started))
        save_policy(self.out_dir, self.policy, self.config.task)


def train(
    config: TrainConfig,
    out_dir: Path | str,
    *,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train the Episode Transformer; returns the summary (also written to ``summary.json``).

    Args:
        config: see :class:`TrainConfig` (``et_agent.config.preset(task)`` for Table 1).
        out_dir: run directory; created if missing.
        resume: continue from ``out_dir/checkpoint.pt`` (an error if it holds a different config).
            Without ``resume`` an existing checkpoint is an error, so nothing is overwritten.
        stop_after: return (with a checkpoint) after this many iterations in this call.
        progress: show a progress bar.

    Raises:
        TrainingDiverged: a loss became NaN/inf; the last good checkpoint stays in ``out_dir``.
        CheckpointError: the checkpoint is missing, corrupt or from another configuration.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_path = out_dir / CHECKPOINT
    if checkpoint_path.exists() and not resume:
        raise CheckpointError(
            f"{checkpoint_path} exists: pass resume=True (--resume) to continue that run, "
            "or choose another output directory"
        )
    torch.set_num_threads(config.threads)
    trainer = Trainer(config, out_dir)
    if resume and checkpoint_path.exists():
        trainer.load_state_dict(load_checkpoint(checkpoint_path))
    _write_json(out_dir / "config.json", config_to_dict(config))
    writer = _tensorboard_writer(out_dir) if config.tensorboard else None
    started = time.perf_counter()
    budget = trainer.total_episodes * trainer.horizon
    bar = tqdm(
        total=budget,
        initial=trainer.env_steps,
        unit="step",
        disable=not progress,
        desc=config.task.removeprefix("ET/"),
        dynamic_ncols=True,
    )

    def log_and_report() -> None:
        row = trainer.log(started)
        bar.set_postfix(ret=f"{row['eval_return']:.3g}", refresh=False)
        if writer is not None:
            for key, value in row.items():
                writer.add_scalar(key, value, row["env_steps"])

    if len(trainer.buffer) == 0:
        log_and_report()  # the initial policy
        trainer.collect(config.n_seed)
        bar.update(trainer.env_steps - bar.n)
        trainer.fit_normalisers()
        bar.set_postfix_str(f"pretraining the model: {config.n_pretrain} updates", refresh=True)
        for _ in range(config.n_pretrain):
            trainer.update_model(trainer.buffer.sample(config.batch_size, trainer.generator))
        trainer.checkpoint(started)

    done_now = 0
    while trainer.iteration < trainer.n_iterations and (
        stop_after is None or done_now < stop_after
    ):
        trainer.collect(config.n_collect)
        try:
            for _ in range(config.n_updates):
                batch = trainer.buffer.sample(config.batch_size, trainer.generator)
                trainer.update_model(batch)
                trainer.update_policy(batch)
        except TrainingDiverged as error:
            bar.close()
            raise TrainingDiverged(
                f"{error}; training stopped, the last good checkpoint is {checkpoint_path} "
                "(resume from it with a lower learning rate, or report the config)"
            ) from None
        trainer.iteration += 1
        done_now += 1
        bar.update(trainer.env_steps - bar.n)
        finished = trainer.iteration == trainer.n_iterations
        if trainer.iteration % config.eval_every == 0 or finished:
            log_and_report()
        if trainer.iteration % config.checkpoint_every == 0 or finished or done_now == stop_after:
            trainer.checkpoint(started)
    bar.close()
    if writer is not None:
        writer.close()
    summary = _summary(trainer)
    _write_json(out_dir / SUMMARY, summary)
    if trainer.rows:
        plot_learning_curve(trainer.rows, out_dir / "learning_curve.png", config.task)
    return summary


def _summary(trainer: Trainer) -> dict[str, Any]:
    first, last = trainer.rows[0], trainer.rows[-1]
    keys = [k for k in last if k.startswith("eval_")]
    return {
        "task": trainer.config.task,
        "seed": trainer.config.seed,
        "finished": trainer.iteration == trainer.n_iterations,
        "iterations": trainer.iteration,
        "env_steps": trainer.env_steps,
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
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _tensorboard_writer(out_dir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as error:  # pragma: no cover - depends on the optional extra
        raise ImportError(
            "tensorboard logging needs the extra: pip install 'et-agent[tensorboard]'"
        ) from error
    return SummaryWriter(str(out_dir / "tensorboard"))
