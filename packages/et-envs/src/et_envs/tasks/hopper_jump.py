"""HopperJump: a planar hopper, dropped from 1.5 m, jumps as high as it can and lands on a goal
(TASKS.md §3).

Recorded state ``e_t`` (17), after step ``t`` (``e_0`` after reset):

====== ===== ==========================================================================
index  size  content
====== ===== ==========================================================================
0:6    6     ``qpos``: x (m), z (m, the torso's height), torso angle, thigh, leg, foot (rad)
6:12   6     ``qvel`` (m/s, rad/s), unclipped
12:15  3     ``foot_site`` world xyz (m)
15     1     torso centre-of-mass height ``h`` (m)
16     1     foot–floor contact flag (1.0 while ``foot_geom`` touches ``floor``, else 0.0)
====== ===== ==========================================================================

Like the reference, the derived quantities (site, centre of mass, contacts) are read as
``mj_step`` leaves them, without another kinematics pass: with RK4 they come from its last stage
evaluation, which lies within about 1e-7 m of the integrated ``qpos``.

Terms of step ``t`` (all from ``e_t``, i.e. after the simulation):

- ``height = h_t``; ``max_height = max(h_1 .. h_t)`` (``e_0``, the drop height, is not counted);
- ``goal_dist = |foot_site − goal|`` (3-D, goal = (goal x, 0, 0));
- ``contact_dist``: ``goal_dist`` at the touchdown record (see :func:`touchdown_index`);
  :data:`UNSET_CONTACT_DIST` (−1) before it (the reference's ``None``; not NaN, so that equal
  episodes have equal ``info`` dicts);
- ``healthy = z > 0.5 and all |(qpos, qvel)[2:]| < 100``;
- ``ctrl_cost = 1e-3 · sum(a_t**2)``.

Rewards:

- ``"markov"``: ``r_t = −3 goal_dist + 3 height + 1 healthy − ctrl_cost``;
- ``"nonmarkov"``: ``r_t = −ctrl_cost`` for ``t < T``; at ``t = T`` additionally
  ``−3 goal_dist + 10 max_height − 2 (contact_dist, or 5 if unset) + 2 healthy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from et_envs.base import TaskEnv, split_params
from et_envs.scenes.hopper_jump import build_hopper_jump
from et_envs.validation import checked_real

QPOS, QVEL, FOOT, HEIGHT, CONTACT = slice(0, 6), slice(6, 12), slice(12, 15), 15, 16
STATE_DIM = 17
REWARD_VARIANTS = ("markov", "nonmarkov")
#: ``contact_dist`` before the touchdown (distances are >= 0).
UNSET_CONTACT_DIST = -1.0
#: Per-variant defaults of the weights that differ between the two rewards.
VARIANT_WEIGHTS = {
    "markov": {"height_weight": 3.0, "healthy_weight": 1.0},
    "nonmarkov": {"height_weight": 10.0, "healthy_weight": 2.0},
}


def touchdown_index(contact: np.ndarray) -> int | None:
    """Index of the first foot–floor contact after the foot has left the floor, or ``None``.

    "Left the floor" means: was in contact, then was not. The hopper starts in the air and
    drops, so the landing of the drop is only the first contact; the record that counts is the
    next contact after the foot has been off the floor again (the landing of the jump), exactly
    as the reference's ``init_floor_contact`` / ``has_left_floor`` / ``contact_with_floor``
    flags. A foot in contact from ``e_0`` on likewise has to leave and come back.

    Args:
        contact: foot–floor contact flags of ``e_0 .. e_t``, shape ``(t + 1,)``, ``t >= 0``;
            bool or 0.0 / 1.0.
    """
    index = 0
    for wanted in (True, False, True):
        rest = contact[index:]
        found = int(rest.argmax() if wanted else rest.argmin())  # the first True / False
        if bool(rest[found]) != wanted:
            return None
        index += found
    return index


@dataclass(frozen=True)
class HopperJumpRewardParams:
    """Constants of the HopperJump rewards (TASKS.md §3); each is also a constructor kwarg.

    ``height_weight`` and ``healthy_weight`` differ between the variants: ``None`` takes the
    variant's value from :data:`VARIANT_WEIGHTS` (see :meth:`variant_weights`).
    """

    goal_dist_weight: float = 3.0
    height_weight: float | None = None
    healthy_weight: float | None = None
    contact_weight: float = 2.0
    missing_contact_dist: float = 5.0
    ctrl_cost_weight: float = 1e-3
    healthy_z: float = 0.5
    healthy_state_bound: float = 100.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if value is not None:
                object.__setattr__(self, name, checked_real("HopperJumpRewardParams", name, value))

    def variant_weights(self, reward: str) -> tuple[float, float]:
        """``(height_weight, healthy_weight)`` of variant ``reward`` (defaults resolved)."""
        if reward not in REWARD_VARIANTS:
            raise ValueError(f"HopperJump: reward must be one of {REWARD_VARIANTS}, got {reward!r}")
        defaults = VARIANT_WEIGHTS[reward]
        height = defaults["height_weight"] if self.height_weight is None else self.height_weight
        healthy = defaults["healthy_weight"] if self.healthy_weight is None else self.healthy_weight
        return height, healthy


def hopper_jump_reward_terms(
    states: np.ndarray,
    actions: np.ndarray,
    goal: np.ndarray,
    is_last: np.ndarray,
    reward: str,
    first: int = 0,
    *,
    params: HopperJumpRewardParams = HopperJumpRewardParams(),
) -> dict[str, np.ndarray]:
    """Rewards of steps ``first+1 .. t`` from the episode so far; pure and vectorised over steps.

    Args:
        states: recorded states ``e_0 .. e_t``, shape ``(t + 1, 17)``.
        actions: clipped actions ``a_1 .. a_t``, shape ``(t, 3)``.
        goal: goal position, shape ``(3,)`` (m).
        is_last: shape ``(t - first,)`` bool, ``True`` for ``t = T``.
        reward: ``"markov"`` or ``"nonmarkov"``.
        first: number of leading steps whose terms are not wanted (``0 <= first < t``).
        params: the reward constants.

    Returns:
        ``reward``, ``height`` (m), ``max_height`` (m), ``goal_dist`` (m), ``contact_dist``
        (m, :data:`UNSET_CONTACT_DIST` until the touchdown), ``healthy`` (bool), ``ctrl_cost``;
        each of shape
        ``(t - first,)``.
    """
    height_weight, healthy_weight = params.variant_weights(reward)
    new = states[first + 1 :]
    height = new[:, HEIGHT]
    max_height = np.maximum.accumulate(states[1:, HEIGHT])[first:]
    offset = new[:, FOOT] - goal
    goal_dist = np.sqrt(np.add.reduce(offset * offset, axis=-1))
    contact_dist = np.full(len(new), UNSET_CONTACT_DIST)
    touchdown = touchdown_index(states[:, CONTACT])
    if touchdown is not None:
        offset = states[touchdown, FOOT] - goal
        contact_dist[max(touchdown - first - 1, 0) :] = np.sqrt(offset @ offset)
    healthy = (new[:, 1] > params.healthy_z) & (
        np.maximum.reduce(np.abs(new[:, 2:12]), axis=-1) < params.healthy_state_bound
    )
    taken = actions[first:]
    ctrl_cost = params.ctrl_cost_weight * np.add.reduce(taken * taken, axis=-1)
    if reward == "markov":
        total = (
            -params.goal_dist_weight * goal_dist
            + height_weight * height
            + healthy_weight * healthy
            - ctrl_cost
        )
    else:
        total = -ctrl_cost
        if is_last.any():  # the final terms are only needed at t = T
            contact_term = np.where(contact_dist < 0.0, params.missing_contact_dist, contact_dist)
            final = (
                -params.goal_dist_weight * goal_dist
                + height_weight * max_height
                - params.contact_weight * contact_term
                + healthy_weight * healthy
            )
            total += np.where(is_last, final, 0.0)
    return {
        "reward": total,
        "height": height,
        "max_height": max_height,
        "goal_dist": goal_dist,
        "contact_dist": contact_dist,
        "healthy": healthy,
        "ctrl_cost": ctrl_cost,
    }


class HopperJumpEnv(TaskEnv):
    """Hopper jump; ``reward="markov"`` (dense) or ``"nonmarkov"`` (final reward at ``T``).

    Observation (16): ``qpos`` (6), ``clip(qvel, ±qvel_clip)`` (6), foot_site − goal (3),
    goal x (1). Context (4): initial thigh, leg, foot angles (rad) and goal x (m), each uniform
    in its range. Reset: ``qpos = (0, init_height, 0, thigh, leg, foot)``, ``qvel = 0``: the
    ``rootz`` slide joint's position is the torso's world height, so the torso starts at
    ``init_height`` m and the hopper drops. Never terminates; truncates at
    ``T = episode_length``. ``info["contact_dist"]`` is ``UNSET_CONTACT_DIST`` (−1) until the
    jump's touchdown. ``**kwargs``: the fields of :class:`HopperJumpRewardParams` and the
    render options of :class:`TaskEnv`.
    """

    camera_config: ClassVar[dict[str, Any]] = {
        "lookat": (0.6, 0.0, 0.7),
        "distance": 3.5,
        "elevation": -15.0,
        "azimuth": 90.0,
    }

    def __init__(
        self,
        reward: str = "markov",
        *,
        frame_skip: int = 4,
        episode_length: int = 250,
        init_height: float = 1.5,
        thigh_range: tuple[float, float] = (-0.5, 0.0),
        leg_range: tuple[float, float] = (-0.2, 0.0),
        foot_range: tuple[float, float] = (0.0, 0.785),
        goal_x_range: tuple[float, float] = (0.3, 1.35),
        qvel_clip: float = 10.0,
        unstable_penalty: float = -100.0,
        **kwargs: Any,
    ) -> None:
        self.reward_params, render_kwargs = split_params(HopperJumpRewardParams, kwargs)
        self.reward_params.variant_weights(reward)  # validates the variant
        self.reward = reward
        self.init_height = checked_real("HopperJump", "init_height", init_height)
        self.qvel_clip = checked_real("HopperJump", "qvel_clip", qvel_clip)
        model = build_hopper_jump()
        self._torso = model.body("torso").id
        self._foot_site = model.site("foot_site").id
        floor, foot = model.geom("floor").id, model.geom("foot_geom").id
        self._foot_floor_pairs = {(floor, foot), (foot, floor)}
        self._goal = np.zeros(3)
        ranges = np.array([thigh_range, leg_range, foot_range, goal_x_range], dtype=np.float64)
        super().__init__(
            model,
            frame_skip=frame_skip,
            episode_length=episode_length,
            observation_dim=16,
            context_space=spaces.Box(ranges[:, 0], ranges[:, 1], dtype=np.float64),
            controlled_qpos=slice(3, 6),
            controlled_qvel=slice(3, 6),
            state_dim=STATE_DIM,
            unstable_penalty=unstable_penalty,
            **render_kwargs,
        )
        self._is_last = np.arange(1, self.episode_length + 1) == self.episode_length

    def _sample_context(self) -> np.ndarray:
        return self.np_random.uniform(self.context_space.low, self.context_space.high)

    def _reset_simulation(self, context: np.ndarray) -> None:
        self.data.qpos[1] = self.init_height
        self.data.qpos[3:6] = context[:3]
        self._goal[0] = context[3]
        self.data.mocap_pos[0] = self._goal

    def _set_control(self, action: np.ndarray) -> None:
        self.data.ctrl[:] = action

    def _foot_on_floor(self) -> bool:
        """Whether MuJoCo reports a contact (within the 1 mm geom margin) of foot and floor."""
        if self.data.ncon == 0:
            return False
        pairs = self._foot_floor_pairs
        return any((g1, g2) in pairs for g1, g2 in self.data.contact.geom.tolist())

    def _record_state(self, out: np.ndarray) -> None:
        data = self.data
        out[QPOS] = data.qpos
        out[QVEL] = data.qvel
        out[FOOT] = data.site_xpos[self._foot_site]
        out[HEIGHT] = data.xipos[self._torso, 2]
        out[CONTACT] = self._foot_on_floor()

    def _observation(self) -> np.ndarray:
        data = self.data
        qvel = np.minimum(np.maximum(data.qvel, -self.qvel_clip), self.qvel_clip)
        return np.concatenate(
            (data.qpos, qvel, data.site_xpos[self._foot_site] - self._goal, self._goal[:1])
        )

    def reward_terms(
        self, states: np.ndarray, actions: np.ndarray, first: int
    ) -> dict[str, np.ndarray]:
        return hopper_jump_reward_terms(
            states,
            actions,
            self._goal,
            self._is_last[first : len(actions)],
            self.reward,
            first,
            params=self.reward_params,
        )
