"""Reacher5d: a 5-link planar arm reaches a goal in the upper half-disc (TASKS.md §1).

Recorded state ``e_t`` (12): joint positions ``q`` (5, rad), joint velocities ``qd`` (5, rad/s),
fingertip xy (2, m), after step ``t`` (``e_0`` after reset).

Rewards use the state *before* the step's action (as the reference does), so the reward of
step ``t`` reads ``e_{t-1}``:

- dense: ``r_t = -|tip - goal| - sum(a_t**2)``
- sparse: ``r_t = -sum(a_t**2)``; at ``t = T`` additionally ``-200 |tip - goal| - 10 sum(qd**2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from et_envs.base import TaskEnv, split_params
from et_envs.scenes.reacher5d import N_LINKS, build_reacher5d
from et_envs.validation import checked_real

Q, QD, TIP = slice(0, 5), slice(5, 10), slice(10, 12)
STATE_DIM = 12
REWARD_VARIANTS = ("dense", "sparse")


@dataclass(frozen=True)
class Reacher5dRewardParams:
    """Constants of the Reacher5d rewards (TASKS.md §1); each is also a constructor kwarg.

    Attributes:
        final_distance_weight: sparse, at ``t = T``: weight of ``|tip - goal|`` (per m).
        final_velocity_weight: sparse, at ``t = T``: weight of ``sum(qd**2)`` (per (rad/s)²).
    """

    final_distance_weight: float = 200.0
    final_velocity_weight: float = 10.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            object.__setattr__(self, name, checked_real("Reacher5dRewardParams", name, value))


def reacher5d_reward_terms(
    pre_states: np.ndarray,
    actions: np.ndarray,
    goal: np.ndarray,
    is_last: np.ndarray,
    reward: str,
    *,
    params: Reacher5dRewardParams = Reacher5dRewardParams(),
) -> dict[str, np.ndarray]:
    """Reward of each step from the state before its action; pure and vectorised over steps.

    Args:
        pre_states: recorded states ``e_{t-1}``, shape ``(n, 12)``.
        actions: clipped actions ``a_t``, shape ``(n, 5)``.
        goal: goal xy, shape ``(2,)`` (m).
        is_last: shape ``(n,)`` bool, ``True`` for ``t = T``.
        reward: ``"dense"`` or ``"sparse"``.
        params: the reward constants.

    Returns:
        ``reward``, ``distance`` (m), ``action_cost`` (``sum a**2``), ``velocity_cost``
        (``sum qd**2``), each of shape ``(n,)``.
    """
    tip_to_goal = pre_states[:, TIP] - goal
    distance = np.sqrt(np.vecdot(tip_to_goal, tip_to_goal))
    action_cost = np.vecdot(actions, actions)
    velocity = pre_states[:, QD]
    velocity_cost = np.vecdot(velocity, velocity)
    if reward == "dense":
        total = -distance - action_cost
    elif reward == "sparse":
        final = (
            params.final_distance_weight * distance + params.final_velocity_weight * velocity_cost
        )
        total = -action_cost - np.where(is_last, final, 0.0)
    else:
        raise ValueError(f"Reacher5d: reward must be one of {REWARD_VARIANTS}, got {reward!r}")
    return {
        "reward": total,
        "distance": distance,
        "action_cost": action_cost,
        "velocity_cost": velocity_cost,
    }


class Reacher5dEnv(TaskEnv):
    """5-link reacher; ``reward="dense"`` (obs 20) or ``"sparse"`` (obs 21, adds ``t / T``).

    Observation: ``cos q`` (5), ``sin q`` (5), goal xy (2), ``qd`` (5), fingertip − goal (3)
    [, ``t / T``]. Context: goal xy (2), with ``y >= 0`` and ``|goal| < goal_radius``.
    Never terminates; truncates at ``T = episode_length``. ``**kwargs``: the fields of
    :class:`Reacher5dRewardParams` and the render options of :class:`TaskEnv`.
    """

    camera_config: ClassVar[dict[str, Any]] = {
        "lookat": (0.0, 0.0, 0.0),
        "distance": 1.9,
        "elevation": -90.0,
        "azimuth": 90.0,
    }

    def __init__(
        self,
        reward: str = "dense",
        *,
        frame_skip: int = 2,
        episode_length: int = 200,
        goal_radius: float = 0.5,
        unstable_penalty: float = -200.0,
        **kwargs: Any,
    ) -> None:
        if reward not in REWARD_VARIANTS:
            raise ValueError(f"Reacher5d: reward must be one of {REWARD_VARIANTS}, got {reward!r}")
        self.reward = reward
        self.goal_radius = checked_real("Reacher5d", "goal_radius", goal_radius)
        if self.goal_radius <= 0:
            raise ValueError(f"Reacher5d: goal_radius must be > 0 (m), got {goal_radius!r}")
        self.reward_params, render_kwargs = split_params(Reacher5dRewardParams, kwargs)
        model = build_reacher5d()
        self._fingertip = model.body("fingertip").id
        self._target = model.body("target").id
        r = self.goal_radius
        super().__init__(
            model,
            frame_skip=frame_skip,
            episode_length=episode_length,
            observation_dim=21 if reward == "sparse" else 20,
            context_space=spaces.Box(np.array([-r, 0.0]), np.array([r, r]), dtype=np.float64),
            controlled_qpos=slice(0, N_LINKS),
            controlled_qvel=slice(0, N_LINKS),
            state_dim=STATE_DIM,
            unstable_penalty=unstable_penalty,
            **render_kwargs,
        )

    def _sample_context(self) -> np.ndarray:
        while True:
            goal = self.np_random.uniform(self.context_space.low, self.context_space.high)
            if np.linalg.norm(goal) < self.goal_radius:
                return goal

    def _check_context(self, context: np.ndarray) -> None:
        if np.linalg.norm(context) >= self.goal_radius:
            raise ValueError(
                f"{self.name}: goal {context} must lie inside the disc |goal| < {self.goal_radius}"
            )

    def _reset_simulation(self, context: np.ndarray) -> None:
        self.data.qpos[N_LINKS:] = context

    def _set_control(self, action: np.ndarray) -> None:
        self.data.ctrl[:] = action

    def _record_state(self, out: np.ndarray) -> None:
        out[Q] = self.data.qpos[:N_LINKS]
        out[QD] = self.data.qvel[:N_LINKS]
        out[TIP] = self.data.xpos[self._fingertip, :2]

    def _observation(self) -> np.ndarray:
        q = self.data.qpos[:N_LINKS]
        tip_to_goal = self.data.xpos[self._fingertip] - self.data.xpos[self._target]
        parts = [np.cos(q), np.sin(q), self._context, self.data.qvel[:N_LINKS], tip_to_goal]
        if self.reward == "sparse":
            parts.append([self._t / self.episode_length])
        return np.concatenate(parts)

    def reward_terms(
        self, states: np.ndarray, actions: np.ndarray, first: int
    ) -> dict[str, np.ndarray]:
        t = len(actions)
        steps = np.arange(first + 1, t + 1)
        return reacher5d_reward_terms(
            states[first:t],
            actions[first:],
            self._context,
            steps == self.episode_length,
            self.reward,
            params=self.reward_params,
        )
