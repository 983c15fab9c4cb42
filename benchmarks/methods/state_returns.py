"""The tasks' returns as differentiable functions of the recorded states, for ``et``'s
``model.return_head="state-reward"`` (:mod:`et_agent.world_model`; issue 35, item 3).

Each function is ``state_return(context (B, d_c), desired (B, T, d_s), states (B, T, d_e)) ->
{name: (B,)}``, named terms in return units, with ``states`` the episodic env's
``info["states"]`` layout (``e_1 .. e_T``, :mod:`et_envs.episodic`). They are the parts of
the task's reward (``et_envs.tasks``, TASKS.md) that are smooth functions of those states,
written in torch from the suite's own constants and state layouts; what they leave out, the
world model's return head learns as a residual (and so does any term named in
``model.state_return_excluded``):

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

The terms are named (:data:`STATE_RETURN_TERMS`: ``terms(context, states) -> {name: (B,)}``),
so that a term can be left to the residual and a tool can say which term a model gets wrong
(``python -m benchmarks.tools.state_return_terms``). The env's default reward constants are
used (the harness makes its envs with them). ``tests/test_state_returns.py`` checks on real
episodes that the return less the sum of the terms is exactly what they leave out.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from et_agent.world_model import StateReturn
from et_envs.tasks import box_push, hopper_jump, reacher5d

#: Largest ``|p·q|`` the rotation distance is taken at (``arccos`` has an infinite slope at 1).
_MAX_COSINE = 1.0 - 1e-7

#: ``terms(context (B, d_c), states (B, T, d_e)) -> {name: (B,)}``, in return units.
Terms = Callable[[Tensor, Tensor], dict[str, Tensor]]


def _distance(offset: Tensor) -> Tensor:
    """Euclidean norm over the last axis; its gradient at 0 is 0, not NaN."""
    return torch.linalg.vector_norm(offset, dim=-1)


def _rotation_distance(p: Tensor, q: Tensor) -> Tensor:
    """``2 arccos|p·q|`` (rad) of quaternions ``(..., 4)``, with ``|p·q|`` capped at
    :data:`_MAX_COSINE`."""
    cosine = (p * q).sum(-1).abs().clamp(max=_MAX_COSINE)
    return 2.0 * torch.arccos(cosine)


def reacher5d_sparse_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """Reacher5d-sparse's final terms (context: goal xy), read from ``e_{T-1}``."""
    params = reacher5d.Reacher5dRewardParams()
    before_last = states[:, -2]
    velocity = before_last[:, reacher5d.QD]
    return {
        "final_distance": -params.final_distance_weight
        * _distance(before_last[:, reacher5d.TIP] - context),
        "final_velocity": -params.final_velocity_weight * (velocity * velocity).sum(-1),
    }


def reacher5d_dense_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """Reacher5d-dense's distance terms of steps 2 .. T (context: goal xy)."""
    tips = states[:, :-1, reacher5d.TIP]  # e_1 .. e_{T-1}
    return {"distance": -_distance(tips - context[:, None]).sum(-1)}


def _goal_distances(context: Tensor, states: Tensor) -> Tensor:
    """HopperJump's ``|foot_t - goal|`` ``(B, T)`` (context[:, 3]: goal x; goal = (x, 0, 0))."""
    goal = torch.zeros_like(states[:, 0, hopper_jump.FOOT])
    goal[:, 0] = context[:, 3]
    return _distance(states[..., hopper_jump.FOOT] - goal[:, None])


def hopper_jump_nonmarkov_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """HopperJump-nonmarkov's final height and goal-distance terms."""
    params = hopper_jump.HopperJumpRewardParams()
    height_weight, _ = params.variant_weights("nonmarkov")
    return {
        "max_height": height_weight * states[:, :, hopper_jump.HEIGHT].amax(dim=1),
        "goal_distance": -params.goal_dist_weight * _goal_distances(context, states)[:, -1],
    }


def hopper_jump_markov_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """HopperJump-markov's height and goal-distance terms of every step."""
    params = hopper_jump.HopperJumpRewardParams()
    height_weight, _ = params.variant_weights("markov")
    return {
        "height": height_weight * states[:, :, hopper_jump.HEIGHT].sum(-1),
        "goal_distance": -params.goal_dist_weight * _goal_distances(context, states).sum(-1),
    }


def _box_push_terms(context: Tensor, states: Tensor, reward: str) -> dict[str, Tensor]:
    """BoxPush's terms but the energy costs (context: goal position (3), quaternion (4))."""
    params = box_push.BoxPushRewardParams()
    q, qd = states[..., box_push.Q], states[..., box_push.QD]
    box = states[..., box_push.BOX_POS]
    q_min, q_max, qd_max = (
        torch.tensor(limit, dtype=states.dtype, device=states.device)
        for limit in (params.q_min, params.q_max, params.qd_max)
    )
    down = torch.tensor(box_push.ROD_DOWN_QUAT, dtype=states.dtype, device=states.device)
    tilt = _rotation_distance(states[..., box_push.ROD_QUAT], down)
    rod_box = _distance(box - states[..., box_push.ROD_TIP]).clamp(*params.rod_box_clip)
    distance = _distance(box - context[:, None, :3])
    rotation = _rotation_distance(states[..., box_push.BOX_QUAT], context[:, None, 3:])
    terms = {
        "joint_limits": -torch.maximum(q - q_max, q_min - q).clamp(min=0.0).sum((1, 2)),
        "joint_velocity_limits": -(qd.abs() - qd_max).clamp(min=0.0).sum((1, 2)),
        "rod_box": -params.rod_box_weight * rod_box.sum(-1),
        "rod_tilt": torch.where(tilt > params.tilt_threshold, tilt / -torch.pi, 0.0).sum(-1),
    }
    if reward == "dense":
        terms["position"] = -params.position_weight * distance.sum(-1)
        terms["rotation"] = -params.rotation_weight / torch.pi * rotation.sum(-1)
    else:
        terms["final_position"] = -params.final_position_weight * distance[:, -1]
        terms["final_rotation"] = -params.final_rotation_weight / torch.pi * rotation[:, -1]
        terms["final_velocity"] = -params.final_velocity_weight * _distance(qd[:, -1])
    return terms


def box_push_dense_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """BoxPush-dense's terms of every step but the energy costs."""
    return _box_push_terms(context, states, "dense")


def box_push_sparse_terms(context: Tensor, states: Tensor) -> dict[str, Tensor]:
    """BoxPush-sparse's shaping terms of every step and its final terms (no energy costs)."""
    return _box_push_terms(context, states, "sparse")


#: Each task's state-return terms, by harness task name.
STATE_RETURN_TERMS: dict[str, Terms] = {
    "Reacher5d-sparse": reacher5d_sparse_terms,
    "Reacher5d-dense": reacher5d_dense_terms,
    "HopperJump-markov": hopper_jump_markov_terms,
    "HopperJump-nonmarkov": hopper_jump_nonmarkov_terms,
    "BoxPush-dense": box_push_dense_terms,
    "BoxPush-sparse": box_push_sparse_terms,
}


def state_return(task: str) -> StateReturn:
    """The state return of harness task ``task``: its named terms
    (:data:`et_agent.world_model.StateReturn`).

    Raises:
        ValueError: the task has none (its name and the tasks that have one are in the message).
    """
    try:
        terms = STATE_RETURN_TERMS[task]
    except KeyError:
        raise ValueError(
            f'model.return_head="state-reward" is not available on {task!r}: its return as '
            f"a function of the recorded states is written for {sorted(STATE_RETURN_TERMS)} only"
        ) from None

    def named_terms(context: Tensor, desired: Tensor, states: Tensor) -> dict[str, Tensor]:
        return terms(context, states)

    named_terms.__name__ = named_terms.__qualname__ = f"state_return[{task}]"
    return named_terms
