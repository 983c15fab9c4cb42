"""Replanning segments: one action = one ProDMP plan = the next ``replan_every`` control steps.

``ReplanningEnv`` (``gymnasium.make(episodic_id, mp="prodmp", replan_every=K, max_plans=M)``)
turns an episodic id into a multi-step env in the style of MP3 (Otto et al. 2023). Plan ``i``
starts at step ``t_i = i K`` from the previous plan's *desired* position and velocity at
``t_i`` (the measured state at reset for plan 0), so the desired trajectory stays continuous in
position and velocity, and is tracked by the PD controller for steps ``t_i + 1 .. t_i + K``;
plan ``M`` (the last one allowed) runs to the episode's end, and no plan runs past step ``T``.
The ProDMP basis is evaluated at the episode's absolute times: a new plan continues the phase.

Observation: the step env's observation after the segment (its layout contains the task
context: Reacher5d the target, BoxPush the goal pose, HopperJump the goal x, with the initial
joint angles in its qpos at reset). Reward: the sum of the segment's step rewards. The episode
ends with step ``T`` (``terminated`` / ``truncated`` exactly as the step env's last step) or
when the simulation goes unstable (``terminated``, that step's reward is the task's
``unstable_penalty``; the observation is then that of the segment's start).

Every segment runs the step env's own control, physics, recording and reward code on the step
env's own episode buffers and counters, so the step env is left exactly as if it had been
stepped with the same PD actions, and the rewards and observations are bitwise the step env's
(cumulative metrics in ``info`` such as BoxPush's ``episode_energy`` are summed in another
order and may differ in the last bit). That means reading and writing the step env's episode
state (``_states``, ``_actions``, ``_t``, ``_ended``, ``_last_obs``), as the episodic env's
tight loop reads ``_states``.

``info`` of ``step`` (n = the plan's steps, ``stop - start``):

- ``desired_trajectory``: ``(n, 2·dof)``, the plan's desired positions then velocities at
  steps ``start + 1 .. stop``; ``states``: ``(n, d_e)``, the recorded states there;
- ``actions``: ``(n, dof)``; ``step_rewards``: ``(n,)`` (their sum is the reward);
- ``plan``: the plan's index (0-based); ``start_step``: ``start``, the steps executed before;
  ``n_steps``: steps executed in this segment (``n`` unless the simulation went unstable; as in
  :class:`~et_envs.episodic.EpisodicEnv` the rows after it repeat the last valid state and
  hold zero actions and rewards);
- ``initial_position``, ``initial_velocity``: ``(dof,)``, the plan's start conditions;
  ``initial_state``: ``(d_e,)``, the recorded state at ``start``; ``context``; ``unstable``;
- every reward component / task metric of the segment's last step, and ``is_success`` at the
  episode's end where the task defines success.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from et_envs.base import TaskEnv
from et_envs.episodic import EpisodicEnv
from et_envs.validation import checked_vector


class ReplanningEnv(EpisodicEnv):
    """Episodic task executed as a sequence of ProDMP plans of ``replan_every`` steps each.

    Args:
        task: the step env, as in :class:`~et_envs.episodic.EpisodicEnv`.
        replan_every: control steps per plan, ``1 <= replan_every <= T``.
        max_plans: the most plans per episode; the last one runs to step ``T``. ``None``: as
            many as the episode needs, ``ceil(T / replan_every)``.
        mp: must be ``"prodmp"`` (a ProMP cannot start at a given velocity).
        **kwargs: everything else :class:`~et_envs.episodic.EpisodicEnv` takes (ProDMP options,
            PD gains, rendering, step-env arguments).
    """

    def __init__(
        self,
        task: type[TaskEnv] | str,
        *,
        replan_every: int,
        max_plans: int | None = None,
        mp: str = "prodmp",
        **kwargs: Any,
    ) -> None:
        if mp != "prodmp":
            raise ValueError(
                f"ReplanningEnv: replanning needs mp='prodmp' (a plan must start at the previous "
                f"plan's position and velocity), got mp={mp!r}"
            )
        super().__init__(task, mp=mp, **kwargs)
        T = self.task_env.episode_length
        if not isinstance(replan_every, (int, np.integer)) or not 1 <= replan_every <= T:
            raise ValueError(
                f"{self.name}: replan_every must be an integer in [1, T = {T}] control steps, "
                f"got {replan_every!r}"
            )
        plans_ok = isinstance(max_plans, (int, np.integer)) and max_plans >= 1
        if max_plans is not None and not plans_ok:
            raise ValueError(
                f"{self.name}: max_plans must be a positive integer or None, got {max_plans!r}"
            )
        self.replan_every = int(replan_every)
        self.max_plans = None if max_plans is None else int(max_plans)
        self.observation_space = self.task_env.observation_space
        self._plan = 0
        self._start_position = np.zeros(self.mp.dof)
        self._start_velocity = np.zeros(self.mp.dof)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (``options={"context": c}`` sets the context); returns the step
        env's observation and reset info."""
        _, info = super().reset(seed=seed, options=options)
        env = self.task_env
        self._plan = 0
        self._start_position = env.data.qpos[env.controlled_qpos].copy()
        self._start_velocity = env.data.qvel[env.controlled_qvel].copy()
        return env._last_obs.copy(), info

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Plan with weights ``action`` and execute the plan's segment of the episode."""
        if not self._ready:
            raise RuntimeError(
                f"{self.name}: call reset() to start an episode (before the first step, and "
                "after an episode ended)"
            )
        weights = checked_vector("MP weights", self.name, action, self.action_space.shape)
        env = self.task_env
        T, start = env.episode_length, env._t
        last_plan = self._plan + 1 == self.max_plans
        stop = T if last_plan else min(start + self.replan_every, T)
        q_des, qd_des = self.mp.trajectory(
            weights, self._start_position, self._start_velocity, start, stop
        )
        info = self._segment(q_des, qd_des, start)
        self._plan += 1
        self._start_position, self._start_velocity = q_des[-1].copy(), qd_des[-1].copy()
        end = start + info["n_steps"]
        env._t = end
        terminated = truncated = False
        if info["unstable"]:
            terminated = True
        else:
            env._last_obs = env._observation()
            if end == T:
                success = env.is_success(env._states)
                if success is not None:
                    info["is_success"] = bool(success)
                terminated = bool(success) and env.terminates_on_success
                truncated = not terminated
        if terminated or truncated:
            env._ended, self._ready = True, False
            if self.render_mode == "rgb_array_list":
                self._frames.append(env.render())
        reward = float(info["step_rewards"].sum())
        return env._last_obs.copy(), reward, terminated, truncated, info

    def _segment(self, q_des: np.ndarray, qd_des: np.ndarray, start: int) -> dict[str, Any]:
        """Track the plan from step ``start`` on the step env's buffers; the segment's info."""
        env, pd = self.task_env, self.controller
        data, states, actions = env.data, env._states, env._actions
        n = len(q_des)
        feedforward = pd.feedforward(q_des, qd_des)
        pos, vel = env.controlled_qpos, env.controlled_qvel
        capture = self.render_mode == "rgb_array_list"
        n_steps, unstable = n, False
        for i in range(n):
            t = start + i
            pd.act(feedforward[i], data.qpos[pos], data.qvel[vel], out=actions[t])
            if capture and t % self.render_every == 0:
                self._frames.append(env.render())
            if not env.advance(actions[t], states[t + 1]):
                n_steps, unstable = i + 1, True
                break
        end = start + n_steps
        rewards = np.zeros(n)
        info: dict[str, Any] = {}
        if unstable:
            if n_steps > 1:
                rewards[: n_steps - 1] = env.reward_terms(states[:end], actions[: end - 1], start)[
                    "reward"
                ]
            rewards[n_steps - 1] = env.unstable_penalty
            if env.is_success(states[: end + 1]) is not None:
                info["is_success"] = False
        else:
            terms = env.reward_terms(states[: end + 1], actions[:end], start)
            rewards[:] = terms.pop("reward")
            info.update({key: float(value[-1]) for key, value in terms.items()})
        segment_states = states[start + 1 : start + 1 + n].copy()
        segment_actions = actions[start : start + n].copy()
        if unstable:
            segment_states[n_steps - 1 :] = states[end - 1]
            segment_actions[n_steps:] = 0.0
        info.update(
            desired_trajectory=np.concatenate([q_des, qd_des], axis=1),
            states=segment_states,
            initial_state=states[start].copy(),
            initial_position=self._start_position,
            initial_velocity=self._start_velocity,
            actions=segment_actions,
            step_rewards=rewards,
            context=self.context,
            plan=self._plan,
            start_step=start,
            n_steps=n_steps,
            unstable=unstable,
        )
        return info


def make_episodic_env(
    task: type[TaskEnv] | str,
    *,
    replan_every: int | None = None,
    max_plans: int | None = None,
    **kwargs: Any,
) -> EpisodicEnv:
    """Entry point of the episodic ids: an :class:`~et_envs.episodic.EpisodicEnv`, or a
    :class:`ReplanningEnv` when ``replan_every`` is given; ``kwargs`` go to the env."""
    if replan_every is None:
        if max_plans is not None:
            raise ValueError(f"max_plans={max_plans!r} needs replan_every (control steps per plan)")
        return EpisodicEnv(task, **kwargs)
    return ReplanningEnv(task, replan_every=replan_every, max_plans=max_plans, **kwargs)
