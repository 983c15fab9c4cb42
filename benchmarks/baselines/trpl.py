"""TRPL: step-based policy gradient with differentiable trust-region projection layers
(Otto et al., 2021, "Differentiable Trust Region Layers for Deep Reinforcement Learning").

The PPO-style learner of ``benchmarks.baselines.onpolicy`` with ``update="projection"``: a
tanh MLP outputs the mean of a diagonal Gaussian over actions, the standard deviations are a
state-independent parameter, and each step's Gaussian is projected onto the trust region of
the sampling policy with ``et_agent.trust_region.project`` (``kl``, ``w2`` or ``frobenius``)
instead of clipping the likelihood ratio.

Hyperparameters (``OnPolicyConfig`` defaults; the same for every task):

===================== ========= ==============================================================
name                  default   source
===================== ========= ==============================================================
steps_per_iteration   2048      Otto et al. 2021, MuJoCo hyperparameter table (as in PPO)
epochs / minibatches  10 / 32   Otto et al. 2021, MuJoCo table (minibatch 64 samples)
gamma / gae_lambda    0.99/0.95 Otto et al. 2021, MuJoCo table
policy_lr / critic_lr 3e-4/3e-4 Otto et al. 2021, MuJoCo table
hidden sizes          (64, 64)  Otto et al. 2021, MuJoCo table (tanh), policy and critic
projection            kl        chosen here: the projection bb-trpl and the ET use
mean_bound            0.03      Otto et al. 2021, MuJoCo table (KL projection)
cov_bound             1e-3      Otto et al. 2021, MuJoCo table (KL projection)
trust_region_weight   8         Otto et al. 2021, MuJoCo table (``alpha`` of the TR loss)
init_std              1.0       chosen here (unit std on actions in [-1, 1], as PPO's default)
max_grad_norm         0.5       chosen here (PPO's default; clips both networks)
===================== ========= ==============================================================

The table values are the ones recalled from the paper's appendix; they were not re-checked
against the PDF in this session (no copy of it is in the repository).
"""

from __future__ import annotations

import torch

from benchmarks.baselines.onpolicy import MLPGaussian, Observations, OnPolicy, OnPolicyConfig


def build(obs_dim: int, action_dim: int, config: OnPolicyConfig) -> OnPolicy:
    """A TRPL learner for a step env with ``obs_dim`` observations and ``action_dim`` actions."""
    if config.update != "projection":
        raise ValueError(f"trpl: update must be 'projection', got {config.update!r}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        policy = MLPGaussian(obs_dim, action_dim, config.hidden_sizes, config.init_std)
    return OnPolicy(policy, Observations(obs_dim), obs_dim, config)
