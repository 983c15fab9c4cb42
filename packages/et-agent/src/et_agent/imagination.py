"""Policy losses computed purely in the world model's imagination (paper §3.2, Eq. 6).

``policy_loss`` samples MP weights for a batch of contexts, unrolls them with the torch movement
primitive (``et_agent.movement``: ProMP or ProDMP),
scores them with a differentiable return predictor and returns the loss whose gradient trains
the policy. The predictor is any callable ``(context (B, d_c), desired (B, T, 2 dof)) ->
return (B,)``: the world model in training, a known function in tests.

Three update rules (``TrainConfig.update``; here ``update`` and ``trust_region``):

- ``backprop`` with trust region (``"trust-region-backprop"``, the paper): ``w ~ pi~`` by
  ``rsample`` from the projection ``pi~`` of ``pi_theta`` onto the trust region around the old
  (EMA) policy; loss ``= -R_hat(c, psi(w)) + beta * KL(pi_theta || stop_grad(pi~))``.
- ``backprop`` without trust region (``"entropy-backprop"``, ablation 1): ``w ~ pi_theta``;
  loss ``= -R_hat - entropy_bonus * H(pi_theta)``.
- ``reinforce`` (``"trust-region-reinforce"``, ablation 3, BB-TRPL in imagination):
  ``w ~ pi~`` without gradient, advantages ``A`` = standardised ``R_hat`` over the batch;
  loss ``= -mean(log pi~(w) A) + beta * KL``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from et_agent.gaussian import Gaussian
from et_agent.trust_region import TrustRegionConfig, project, projection_stats, trust_region_loss

ReturnPredictor = Callable[[Tensor, Tensor], Tensor]
#: ``(weights (B, d), q0 (B, dof), qd0 (B, dof)) -> model input``: the torch movement
#: primitive, or any encoding a world model reads (the MP weights for ``"mlp-weights"``).
Encoder = Callable[[Tensor, Tensor, Tensor], Tensor]


def policy_loss(
    policy: Callable[[Tensor], Gaussian],
    old_policy: Callable[[Tensor], Gaussian] | None,
    predict_return: ReturnPredictor,
    encode: Encoder,
    context: Tensor,
    q0: Tensor,
    qd0: Tensor,
    *,
    update: str,
    trust_region: TrustRegionConfig | None,
    entropy_bonus: float,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Loss of one imagined policy update and its diagnostics.

    Args:
        policy: ``context -> Gaussian`` over MP weights (the one being trained).
        old_policy: the EMA old policy; required with a trust region, ignored without.
        predict_return: differentiable return predictor (see the module docstring).
        encode: the model input of sampled weights, ``(w, q0, qd0) ->`` the desired
            trajectory ``(B, T, 2 dof)`` of the task's torch movement primitive
            (``et_agent.movement.torch_primitive``), or another :data:`Encoder` whose output
            ``predict_return`` takes in its place (the weights for ``"mlp-weights"``).
        context: ``(B, d_c)``; q0, qd0: ``(B, dof)`` start positions and velocities for those
            contexts.
        update: ``"backprop"`` or ``"reinforce"``.
        trust_region: projection settings, or ``None`` for the no-trust-region ablation.
        entropy_bonus: entropy weight, used only without a trust region.
        generator: torch RNG for the samples.

    Returns:
        ``(loss, stats)``: the scalar loss and detached 0-d tensors for logging
        (``et_agent.loop.StatsLog`` reads them once per row; ``predicted_return``,
        ``entropy``, and with a trust region ``tr_loss_mean``, ``tr_loss_cov`` and the
        projection activity of :func:`projection_stats`).
    """
    dist = policy(context)
    stats: dict[str, Tensor] = {"entropy": dist.entropy().mean().detach()}
    if trust_region is None:
        if update != "backprop":
            raise ValueError(f"policy_loss: update {update!r} needs a trust region")
        weights = dist.rsample(generator=generator)
        predicted = predict_return(context, encode(weights, q0, qd0))
        loss = -predicted.mean() - entropy_bonus * dist.entropy().mean()
        stats["predicted_return"] = predicted.mean().detach()
        return loss, stats

    if old_policy is None:
        raise ValueError("policy_loss: a trust region needs the old policy")
    old = old_policy(context)
    projected = project(dist, old, trust_region)
    tr_loss = trust_region_loss(dist, projected, trust_region)
    if update == "backprop":
        weights = projected.rsample(generator=generator)
        predicted = predict_return(context, encode(weights, q0, qd0))
        objective = -predicted.mean()
    elif update == "reinforce":
        with torch.no_grad():
            weights = projected.rsample(generator=generator)
            predicted = predict_return(context, encode(weights, q0, qd0))
            advantage = (predicted - predicted.mean()) / (predicted.std() + 1e-8)
        objective = -(projected.log_prob(weights) * advantage).mean()
    else:
        raise ValueError(f"policy_loss: update must be 'backprop' or 'reinforce', got {update!r}")
    stats.update(
        predicted_return=predicted.mean().detach(),
        tr_loss_mean=tr_loss.mean.detach(),
        tr_loss_cov=tr_loss.cov.detach(),
        **projection_stats(dist, projected, old, trust_region).as_dict(),
    )
    return objective + tr_loss.total, stats
