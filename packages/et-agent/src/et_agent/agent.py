"""The Episode Transformer agent: Algorithm 1's learner, without files, schedules or logging.

:class:`EpisodeTransformer` owns the policy ``pi_theta``, its EMA old policy, the world model
``g_phi``, their optimisers, the episode buffer and the one torch generator every random number
of the learner comes from. :meth:`~EpisodeTransformer.start` collects the ``n_seed`` episodes
and pretrains the model; :meth:`~EpisodeTransformer.train_iteration` collects ``n_collect``
episodes and then ``n_updates`` times samples one batch uniformly from all episodes and runs
:meth:`~EpisodeTransformer.update_model` and :meth:`~EpisodeTransformer.update_policy` on it
(the policy update uses the batch's contexts, as in the pseudocode). ``et_agent.loop.Loop``
drives it; ``et_agent.train`` is the ``et-train`` shell around that.

The agent sees the task only through the episodic env's interface (contexts, MP weights,
returns, recorded states, ``info``): it knows nothing about MuJoCo.

Model quality (:meth:`~EpisodeTransformer.model_quality`): every episode collected after the
seed phase is scored by the model (one forward pass per collection, in evaluation mode)
*before* it enters the buffer, so its prediction is held-out; the shells report the R², rank
correlation and absolute error of those predictions (:mod:`et_agent.metrics`) once per log row,
with the mean over-prediction on the evaluation episodes (``model_gap``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from torch import Tensor

from et_agent import metrics
from et_agent.buffer import EpisodeBatch, EpisodeBuffer
from et_agent.config import TrainConfig, cosine_lr, iterations_of
from et_agent.device import resolve_device
from et_agent.gaussian import NonFiniteGaussian
from et_agent.imagination import policy_loss
from et_agent.loop import Collector, Episodes, Stats, TrainingDiverged
from et_agent.movement import torch_primitive
from et_agent.policy import EMAPolicy, GaussianPolicy, NumpyPolicy
from et_agent.world_model import (
    ModelBatch,
    StateReturn,
    build_world_model,
    evaluating,
    fit_step,
)


class EpisodeTransformer:
    """The learner of one run on ``env`` (see the module docstring).

    Construction seeds torch's global generator with ``config.seed`` (network initialisation,
    and dropout if the model uses it) and the agent's own generator (sampling of weights and
    batches). Networks, buffer and generator live on ``config.device``
    (:func:`et_agent.device.resolve_device`); :meth:`act` takes contexts on any device.

    Args:
        config: the run's configuration (its algorithm and network fields are used here).
        env: the episodic env it will act in (shapes, movement primitive ``env.unwrapped.mp``,
            ProMP or ProDMP, and recorded-state size).
        capacity: most episodes the buffer holds (the run's budget in episodes).
        state_return: the task's return as a function of the recorded states, for
            ``config.model.return_head == "state-reward"``
            (:data:`et_agent.world_model.StateReturn`); ``None`` otherwise.
    """

    def __init__(
        self,
        config: TrainConfig,
        env: gymnasium.Env,
        capacity: int,
        state_return: StateReturn | None = None,
    ) -> None:
        self.config = config
        self.device = device = resolve_device(config.device)
        torch.manual_seed(config.seed)
        self.generator = torch.Generator(device=device).manual_seed(config.seed)
        episodic = env.unwrapped
        self.mp = torch_primitive(episodic.mp).to(device)
        context_dim = env.observation_space.shape[0]
        weight_dim = env.action_space.shape[0]
        self.episode_length = episodic.mp.T
        self.policy = GaussianPolicy(context_dim, weight_dim, config.policy).to(device)
        self.old_policy = EMAPolicy(self.policy, config.ema_decay, config.ema_decay_cov).to(device)
        self.model = build_world_model(
            context_dim,
            self.episode_length,
            2 * self.mp.dof,
            weight_dim,
            episodic.state_dim,
            config.model,
            state_return,
        ).to(device)
        self.policy_optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.policy_lr)
        if config.model_weight_decay > 0:
            self.model_optimizer = torch.optim.AdamW(
                self.model.parameters(), lr=config.model_lr, weight_decay=config.model_weight_decay
            )
        else:
            self.model_optimizer = torch.optim.Adam(self.model.parameters(), lr=config.model_lr)
        # iterations of the whole budget (the buffer holds every episode of the run)
        self.iterations = max(1, iterations_of(config, capacity))
        self.buffer = EpisodeBuffer(
            capacity,
            context_dim,
            weight_dim,
            self.mp.dof,
            self.episode_length,
            episodic.state_dim,
            device=device,
        )
        self._sample = NumpyPolicy(lambda context: self.act(context, deterministic=False))
        # (predicted, real) returns of the episodes collected since the last model_quality()
        self._held_out: list[tuple[Tensor, Tensor]] = []

    # ------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, context: Tensor, deterministic: bool = False) -> Tensor:
        """MP weights ``(B, d)`` for contexts ``(B, d_c)`` float32: the policy's mean if
        ``deterministic``, else a sample drawn with the agent's generator; on the agent's
        device."""
        context = context.to(self.device)
        if deterministic:
            return self.policy.mean_action(context)
        return self.policy(context).rsample(generator=self.generator)

    def collect(self, collector: Collector, n: int, *, score: bool = True) -> None:
        """``n`` episodes with sampled weights, stored in the buffer; with ``score``, the
        model's predictions of their returns are kept first (for :meth:`model_quality`)."""
        episodes = collector.collect(self._sample, n)
        if score:
            returns = torch.as_tensor(episodes.returns, dtype=torch.float32)
            self._held_out.append((self.predict_returns(episodes), returns))
        for context, weights, episode_return, info in zip(
            episodes.contexts, episodes.weights, episodes.returns, episodes.infos, strict=True
        ):
            self.buffer.add(
                context,
                weights,
                info["initial_position"],
                info["initial_velocity"],
                info["states"],
                episode_return,
            )

    # ------------------------------------------------------------------ Algorithm 1

    def start(self, collector: Collector) -> list[Stats]:
        """The seed phase: ``n_seed`` episodes with the initial policy, the normalisers fitted
        to them, then ``n_pretrain`` model updates; their statistics."""
        self.collect(collector, self.config.n_seed, score=False)  # no model yet
        self.fit_normalisers()
        return [self.update_model(self.sample_batch()) for _ in range(self.config.n_pretrain)]

    def train_iteration(self, collector: Collector) -> list[Stats]:
        """``n_collect`` episodes, then ``n_updates`` model and ``n_policy_updates`` policy
        updates (``TrainConfig``: one batch per pair); their statistics."""
        self.collect(collector, self.config.n_collect)
        every = self.config.refit_normalisers_every
        if every is not None and self.iterations_done % every == 0:
            self.fit_normalisers()
        if self.config.model_lr_final is not None:
            lr = cosine_lr(
                self.config.model_lr,
                self.config.model_lr_final,
                self.iterations_done,
                self.iterations,
            )
            for group in self.model_optimizer.param_groups:
                group["lr"] = lr
        n_model = self.config.n_updates
        n_policy = self.config.n_policy_updates
        n_policy = n_model if n_policy is None else n_policy
        stats = []
        for update in range(max(n_model, n_policy)):
            batch = self.sample_batch()
            if update < n_model:
                stats.append(self.update_model(batch))
            if update < n_policy:
                stats.append(self.update_policy(batch))
        return stats

    @property
    def iterations_done(self) -> int:
        """Iterations whose episodes are in the buffer (0 during and after the seed phase)."""
        return max(0, len(self.buffer) - self.config.n_seed) // self.config.n_collect

    def fit_normalisers(self) -> None:
        """Fit the world model's normalisers to every episode in the buffer."""
        data = self.buffer.all()
        with torch.no_grad():
            self.model.fit_normalisers(data.context, self.desired(data), data.states, data.returns)

    def sample_batch(self) -> EpisodeBatch:
        """``batch_size`` episodes drawn with replacement from the buffer: uniformly, or
        recency-weighted with ``config.sample_half_life``."""
        return self.buffer.sample(
            self.config.batch_size, self.generator, self.config.sample_half_life
        )

    def encode(self, weights: Tensor, q0: Tensor, qd0: Tensor) -> Tensor:
        """The model's input for MP weights ``(B, d)`` and start positions and velocities
        ``(B, dof)``: the desired trajectory ``(B, T, 2 dof)``, or the weights themselves for
        ``"mlp-weights"``."""
        if self.config.model.architecture == "mlp-weights":
            return weights
        return self.mp(weights, q0, qd0)

    def desired(self, batch: EpisodeBatch) -> Tensor:
        """The model input of a batch (:meth:`encode`; desired trajectories ``(B, T, 2 dof)``
        for the trajectory models), recomputed from its weights."""
        return self.encode(batch.weights, batch.q0, batch.qd0)

    @torch.no_grad()
    def predict_returns(self, episodes: Episodes) -> Tensor:
        """The model's ``R_hat`` ``(N,)`` in return units, on the CPU, for episodes the env ran
        (their contexts, weights and ``info["initial_position"]`` / ``["initial_velocity"]``),
        in evaluation mode."""

        def tensor(values) -> Tensor:
            return torch.as_tensor(np.asarray(values), dtype=torch.float32, device=self.device)

        q0 = tensor([info["initial_position"] for info in episodes.infos])
        qd0 = tensor([info["initial_velocity"] for info in episodes.infos])
        weights = tensor(episodes.weights)
        with evaluating(self.model):
            predicted = self.model.predict_return(
                tensor(episodes.contexts), self.encode(weights, q0, qd0)
            )
        return predicted.cpu()

    def model_quality(self, evaluation: Episodes | None = None) -> Stats:
        """:data:`et_agent.metrics.QUALITY_COLUMNS` for the episodes collected since the last
        call (then forgotten) and, as ``model_gap``, for ``evaluation`` (the policy-mean
        episodes of the log row; NaN when ``None``, empty, or before the model exists).

        The predictions were made before the episodes were trained on. NaN where a metric is
        undefined (see :mod:`et_agent.metrics`; e.g. fewer than 2 episodes since the last row).
        """
        if self._held_out:
            predicted, real = (torch.cat(parts) for parts in zip(*self._held_out, strict=True))
        else:
            predicted = real = torch.zeros(0)
        self._held_out = []
        stats = metrics.return_prediction_quality(predicted.numpy(), real.numpy())
        if evaluation is None or len(evaluation.returns) == 0 or len(self.buffer) == 0:
            stats["model_gap"] = float("nan")
        else:
            stats["model_gap"] = metrics.gap(
                self.predict_returns(evaluation).numpy(), evaluation.returns
            )
        return stats

    def update_model(self, batch: EpisodeBatch) -> Stats:
        """One world-model step on ``batch`` (Eq. 4); ``model_loss``, ``model_return_loss``,
        ``model_state_loss``, ``model_grad_norm`` (0-d tensors: :class:`~et_agent.loop.StatsLog`
        reads them once per row; the loss's finiteness check is this update's one host sync).

        Raises:
            TrainingDiverged: the loss is NaN or inf.
        """
        with torch.no_grad():
            desired = self.desired(batch)
        states = batch.states if self.config.model.predict_states else None
        stats = fit_step(
            self.model,
            self.model_optimizer,
            ModelBatch(batch.context, desired, states, batch.returns),
        )
        if not torch.isfinite(torch.as_tensor(stats["loss"])):
            raise TrainingDiverged(f"model_loss is {float(stats['loss'])} in a model update")
        return {f"model_{key}": value for key, value in stats.items()}

    def update_policy(self, batch: EpisodeBatch) -> Stats:
        """One imagined update (Eq. 6) of theta on the batch's contexts, then the EMA update
        of the old policy; ``policy_loss`` and the diagnostics of ``policy_loss()``.

        The model scores imagined trajectories in evaluation mode (no dropout), in its
        normalised return units or in return units (``config.policy_return_units``); with
        ``config.ensemble_penalty`` the score is the members' mean minus ``lambda`` times
        their std. Its parameters get no gradient.

        Raises:
            TrainingDiverged: the loss is NaN or inf (checked before the step, so the policy
                stays as it was), or the policy's output is (an earlier step overflowed it,
                e.g. with ``policy_lr=1e30``).
        """
        config = self.config

        normalised = config.policy_return_units == "normalised"

        def predict(context: Tensor, desired: Tensor) -> Tensor:
            if config.ensemble_penalty > 0:  # the config ensures an ensemble
                members = self.model.predict_members(context, desired, normalised)
                return members.mean(0) - config.ensemble_penalty * members.std(0)
            return self.model.predict_return(context, desired, normalised=normalised)

        self.model.requires_grad_(False)
        self.model.eval()
        try:
            loss, stats = policy_loss(
                self.policy,
                self.old_policy,
                predict,
                self.encode,
                batch.context,
                batch.q0,
                batch.qd0,
                update=config.update,
                trust_region=config.trust_region,
                entropy_bonus=config.entropy_bonus,
                generator=self.generator,
                imagination=config.imagination,
            )
            if not torch.isfinite(loss):
                raise TrainingDiverged(f"policy_loss is {float(loss)} in a policy update")
            self.policy_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.policy_optimizer.step()
        except NonFiniteGaussian as error:  # the policy's output overflowed in an earlier step
            raise TrainingDiverged(f"{error} in a policy update") from None
        finally:
            self.model.requires_grad_(True)
            self.model.train()
        self.old_policy.update(self.policy)
        return {"policy_loss": loss.detach(), **stats}

    # ------------------------------------------------------------------ state

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers, buffer and generator (tensors and numbers only)."""
        return {
            "policy": self.policy.state_dict(),
            "old_policy": self.old_policy.state_dict(),
            "model": self.model.state_dict(),
            "policy_optimizer": self.policy_optimizer.state_dict(),
            "model_optimizer": self.model_optimizer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "torch_generator": self.generator.get_state(),
            "held_out": [torch.stack(pair) for pair in self._held_out],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (``KeyError`` / ``ValueError`` / ``RuntimeError`` on a
        state of another shape; the shells turn them into ``CheckpointError``)."""
        self.policy.load_state_dict(state["policy"])
        self.old_policy.load_state_dict(state["old_policy"])
        self.model.load_state_dict(state["model"])
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        self.model_optimizer.load_state_dict(state["model_optimizer"])
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["torch_generator"])
        self._held_out = [(pair[0].clone(), pair[1].clone()) for pair in state["held_out"]]
