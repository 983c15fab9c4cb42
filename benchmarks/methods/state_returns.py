"""The tasks' returns as differentiable functions of the recorded states, for ``et``'s
``model.return_head="state-reward"`` (:mod:`et_agent.world_model`; issue 35, item 3).

Each function is ``state_return(context (B, d_c), desired (B, T, d_s), states (B, T, d_e)) ->
(B,)`` in return units, with ``states`` the episodic env's ``info["states"]`` layout
(``e_1 .. e_T``, :mod:`et_envs.episodic`). It is the part of the task's reward
(``et_envs.tasks``, TASKS.md) that is a smooth function of those states, written in torch from
the suite's own constants and state layouts; what it leaves out, the world model's return head
learns as a residual:

- ``Reacher5d-sparse``: the final step's ``-200 |tip - goal| - 10 sum(qd**2)``, read from
  ``e_{T-1}`` (rewards use the state before the step's action); left out: the action costs.
- ``Reacher5d-dense``: ``-sum_t |tip - goal|`` over ``e_1 .. e_{T-1}``; left out: ``e_0``'s
  distance (a constant of the context) and the action costs.
- ``HopperJump-nonmarkov``: the final step's ``10 max(h_1 .. h_T) - 3 |foot_T - goal|``; left
  out: the control costs, the touchdown distance (a contact event) and the healthy bonus.

The env's default reward constants are used (the harness makes its envs with them).
``tests/test_state_returns.py`` checks on real episodes that return minus function is exactly
the left-out terms.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from et_agent.world_model import StateReturn
from et_envs.tasks import hopper_jump, reacher5d


def _distance(offset: Tensor) -> Tensor:
    """Euclidean norm over the last axis; its gradient at 0 is 0, not NaN."""
    return torch.linalg.vector_norm(offset, dim=-1)


def reacher5d_sparse(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """Reacher5d-sparse's final terms (context: goal xy)."""
    params = reacher5d.Reacher5dRewardParams()
    before_last = states[:, -2]  # e_{T-1}
    distance = _distance(before_last[:, reacher5d.TIP] - context)
    velocity = before_last[:, reacher5d.QD]
    return -(
        params.final_distance_weight * distance
        + params.final_velocity_weight * (velocity * velocity).sum(-1)
    )


def reacher5d_dense(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """Reacher5d-dense's distance terms of steps 2 .. T (context: goal xy)."""
    tips = states[:, :-1, reacher5d.TIP]  # e_1 .. e_{T-1}
    return -_distance(tips - context[:, None]).sum(-1)


def hopper_jump_nonmarkov(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """HopperJump-nonmarkov's final height and goal-distance terms (context[:, 3]: goal x)."""
    params = hopper_jump.HopperJumpRewardParams()
    height_weight, _ = params.variant_weights("nonmarkov")
    max_height = states[:, :, hopper_jump.HEIGHT].amax(dim=1)
    goal = torch.zeros_like(states[:, -1, hopper_jump.FOOT])
    goal[:, 0] = context[:, 3]
    goal_dist = _distance(states[:, -1, hopper_jump.FOOT] - goal)
    return height_weight * max_height - params.goal_dist_weight * goal_dist


STATE_RETURNS: dict[str, Callable[[Tensor, Tensor, Tensor], Tensor]] = {
    "Reacher5d-sparse": reacher5d_sparse,
    "Reacher5d-dense": reacher5d_dense,
    "HopperJump-nonmarkov": hopper_jump_nonmarkov,
}


def state_return(task: str) -> StateReturn:
    """The state-return function of harness task ``task``.

    Raises:
        ValueError: the task has none (its name and the tasks that have one are in the message).
    """
    try:
        return STATE_RETURNS[task]
    except KeyError:
        raise ValueError(
            f'model.return_head="state-reward" is not available on {task!r}: its return as '
            f"a function of the recorded states is written for {sorted(STATE_RETURNS)} only"
        ) from None
