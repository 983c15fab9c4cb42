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
- ``HopperJump-markov``: ``sum_t 3 h_t - 3 |foot_t - goal|`` over ``e_1 .. e_T``; left out: the
  control costs and the healthy bonus.
- ``BoxPush-dense`` / ``BoxPush-sparse``: every term of every step (joint limits, rod-to-box,
  rod tilt, box position and rotation; sparse: the final position, rotation and velocity
  terms) but the energy costs, which are left out. The rotation distance ``2 arccos|p·q|`` is
  taken at ``|p·q| <= 1 - 1e-7`` so that its gradient stays finite (the env's value differs
  only within 1e-3 rad of the goal rotation).

The env's default reward constants are used (the harness makes its envs with them).
``tests/test_state_returns.py`` checks on real episodes that return minus function is exactly
the left-out terms.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from et_agent.world_model import StateReturn
from et_envs.tasks import box_push, hopper_jump, reacher5d

#: Largest ``|p·q|`` the rotation distance is taken at (``arccos`` has an infinite slope at 1).
_MAX_COSINE = 1.0 - 1e-7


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


def _goal_distances(context: Tensor, states: Tensor) -> Tensor:
    """HopperJump's ``|foot_t - goal|`` ``(B, T)`` (context[:, 3]: goal x; goal = (x, 0, 0))."""
    goal = torch.zeros_like(states[:, 0, hopper_jump.FOOT])
    goal[:, 0] = context[:, 3]
    return _distance(states[..., hopper_jump.FOOT] - goal[:, None])


def hopper_jump_nonmarkov(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """HopperJump-nonmarkov's final height and goal-distance terms."""
    params = hopper_jump.HopperJumpRewardParams()
    height_weight, _ = params.variant_weights("nonmarkov")
    max_height = states[:, :, hopper_jump.HEIGHT].amax(dim=1)
    return (
        height_weight * max_height
        - params.goal_dist_weight * _goal_distances(context, states)[:, -1]
    )


def hopper_jump_markov(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """HopperJump-markov's height and goal-distance terms of every step."""
    params = hopper_jump.HopperJumpRewardParams()
    height_weight, _ = params.variant_weights("markov")
    heights = states[:, :, hopper_jump.HEIGHT]
    steps = height_weight * heights - params.goal_dist_weight * _goal_distances(context, states)
    return steps.sum(-1)


def _rotation_distance(p: Tensor, q: Tensor) -> Tensor:
    """``2 arccos|p·q|`` (rad) of quaternions ``(..., 4)``, with ``|p·q|`` capped at
    :data:`_MAX_COSINE`."""
    cosine = (p * q).sum(-1).abs().clamp(max=_MAX_COSINE)
    return 2.0 * torch.arccos(cosine)


def _box_push(context: Tensor, states: Tensor, reward: str) -> Tensor:
    """BoxPush's return less its energy costs (context: goal position (3), quaternion (4))."""
    params = box_push.BoxPushRewardParams()
    q, qd = states[..., box_push.Q], states[..., box_push.QD]
    box = states[..., box_push.BOX_POS]
    q_min, q_max, qd_max = (
        torch.tensor(limit, dtype=states.dtype, device=states.device)
        for limit in (params.q_min, params.q_max, params.qd_max)
    )
    violation = torch.maximum(q - q_max, q_min - q).clamp(min=0.0)
    violation = violation + (qd.abs() - qd_max).clamp(min=0.0)
    rod_box = _distance(box - states[..., box_push.ROD_TIP]).clamp(*params.rod_box_clip)
    down = torch.as_tensor(box_push.ROD_DOWN_QUAT, dtype=states.dtype, device=states.device)
    tilt = _rotation_distance(states[..., box_push.ROD_QUAT], down)
    tilt_penalty = torch.where(tilt > params.tilt_threshold, tilt / -torch.pi, 0.0)
    shaping = -violation.sum(-1) - params.rod_box_weight * rod_box + tilt_penalty  # (B, T)
    goal_pos, goal_quat = context[:, None, :3], context[:, None, 3:]
    distance = _distance(box - goal_pos)
    rotation = _rotation_distance(states[..., box_push.BOX_QUAT], goal_quat)
    if reward == "dense":
        steps = (
            shaping
            - params.position_weight * distance
            - params.rotation_weight / torch.pi * rotation
        )
        return steps.sum(-1)
    final = (
        params.final_position_weight * distance[:, -1]
        + params.final_rotation_weight / torch.pi * rotation[:, -1]
        + params.final_velocity_weight * _distance(qd[:, -1])
    )
    return shaping.sum(-1) - final


def box_push_dense(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """BoxPush-dense's return less its energy costs."""
    return _box_push(context, states, "dense")


def box_push_sparse(context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
    """BoxPush-sparse's return less its energy costs."""
    return _box_push(context, states, "sparse")


STATE_RETURNS: dict[str, Callable[[Tensor, Tensor, Tensor], Tensor]] = {
    "Reacher5d-sparse": reacher5d_sparse,
    "Reacher5d-dense": reacher5d_dense,
    "HopperJump-markov": hopper_jump_markov,
    "HopperJump-nonmarkov": hopper_jump_nonmarkov,
    "BoxPush-dense": box_push_dense,
    "BoxPush-sparse": box_push_sparse,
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
