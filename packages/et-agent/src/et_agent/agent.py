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
"""

from __future__ import annotations

from typing import Any

import gymnasium
import torch
from torch import Tensor

from et_agent.buffer import EpisodeBatch, EpisodeBuffer
from et_agent.config import TrainConfig
from et_agent.device import resolve_device
from et_agent.imagination import policy_loss
from et_agent.loop import Collector, Stats, TrainingDiverged
from et_agent.movement import TorchProMP
from et_agent.policy import EMAPolicy, GaussianPolicy, NumpyPolicy
from et_agent.world_model import ModelBatch, WorldModel, fit_step


class EpisodeTransformer:
    """The learner of one run on ``env`` (see the module docstring).

    Construction seeds torch's global generator with ``config.seed`` (network initialisation,
    and dropout if the model uses it) and the agent's own generator (sampling of weights and
    batches). Networks, buffer and generator live on ``config.device``
    (:func:`et_agent.device.resolve_device`); :meth:`act` takes contexts on any device.

    Args:
        config: the run's configuration (its algorithm and network fields are used here).
        env: the episodic env it will act in (shapes, ProMP basis and recorded-state size).
        capacity: most episodes the buffer holds (the run's budget in episodes).
    """

    def __init__(self, config: TrainConfig, env: gymnasium.Env, capacity: int) -> None:
        self.config = config
        self.device = device = resolve_device(config.device)
        torch.manual_seed(config.seed)
        self.generator = torch.Generator(device=device).manual_seed(config.seed)
        episodic = env.unwrapped
        self.promp = TorchProMP(episodic.promp).to(device)
        context_dim = env.observation_space.shape[0]
        weight_dim = env.action_space.shape[0]
        self.horizon = episodic.promp.T
        self.policy = GaussianPolicy(context_dim, weight_dim, config.policy).to(device)
        self.old_policy = EMAPolicy(self.policy, config.ema_decay).to(device)
        self.model = WorldModel(
            context_dim, self.horizon, 2 * self.promp.dof, episodic.state_dim, config.model
        ).to(device)
        self.policy_optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.policy_lr)
        self.model_optimizer = torch.optim.Adam(self.model.parameters(), lr=config.model_lr)
        self.buffer = EpisodeBuffer(
            capacity,
            context_dim,
            weight_dim,
            self.promp.dof,
            self.horizon,
            episodic.state_dim,
            device=device,
        )
        self._sample = NumpyPolicy(lambda context: self.act(context, deterministic=False))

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

    def collect(self, collector: Collector, n: int) -> None:
        """``n`` episodes with sampled weights, stored in the buffer."""
        episodes = collector.collect(self._sample, n)
        for context, weights, episode_return, info in zip(
            episodes.contexts, episodes.weights, episodes.returns, episodes.infos, strict=True
        ):
            self.buffer.add(
                context, weights, info["initial_position"], info["states"], episode_return
            )

    # ------------------------------------------------------------------ Algorithm 1

    def start(self, collector: Collector) -> list[Stats]:
        """The seed phase: ``n_seed`` episodes with the initial policy, the normalisers fitted
        to them, then ``n_pretrain`` model updates; their statistics."""
        self.collect(collector, self.config.n_seed)
        self.fit_normalisers()
        return [self.update_model(self.sample_batch()) for _ in range(self.config.n_pretrain)]

    def train_iteration(self, collector: Collector) -> list[Stats]:
        """``n_collect`` episodes, then ``n_updates`` model + policy updates; their statistics."""
        self.collect(collector, self.config.n_collect)
        stats = []
        for _ in range(self.config.n_updates):
            batch = self.sample_batch()
            stats += [self.update_model(batch), self.update_policy(batch)]
        return stats

    def fit_normalisers(self) -> None:
        """Fit the world model's normalisers to every episode in the buffer."""
        data = self.buffer.all()
        with torch.no_grad():
            self.model.fit_normalisers(data.context, self.desired(data), data.states, data.returns)

    def sample_batch(self) -> EpisodeBatch:
        """``batch_size`` episodes drawn uniformly (with replacement) from the buffer."""
        return self.buffer.sample(self.config.batch_size, self.generator)

    def desired(self, batch: EpisodeBatch) -> Tensor:
        """Desired trajectories ``(B, T, 2 dof)`` of a batch, recomputed from its weights."""
        return self.promp(batch.weights, batch.q0)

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

        The model scores imagined trajectories in its normalised return units (the scale the
        trust-region weight ``beta`` is set for); its parameters get no gradient.

        Raises:
            TrainingDiverged: the loss is NaN or inf (checked before the step, so the policy
                stays as it was).
        """
        config = self.config

        def predict_normalised_return(context: Tensor, desired: Tensor) -> Tensor:
            return self.model.predict_return(context, desired, normalised=True)

        self.model.requires_grad_(False)
        try:
            loss, stats = policy_loss(
                self.policy,
                self.old_policy,
                predict_normalised_return,
                self.promp,
                batch.context,
                batch.q0,
                update="reinforce" if config.update == "trust-region-reinforce" else "backprop",
                trust_region=None if config.update == "entropy-backprop" else config.trust_region,
                entropy_bonus=config.entropy_bonus,
                generator=self.generator,
            )
            if not torch.isfinite(loss):
                raise TrainingDiverged(f"policy_loss is {float(loss)} in a policy update")
            self.policy_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.policy_optimizer.step()
        finally:
            self.model.requires_grad_(True)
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
