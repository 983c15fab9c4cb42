"""NDP: the policy's action means are the PD law on the NumPy DMP's plan, it replans every k
steps, learns a toy point-mass task and resumes exactly (harness run: tests/test_trpl.py)."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium import spaces

from benchmarks.baselines import ndp
from benchmarks.baselines.onpolicy import OnPolicy, OnPolicyConfig
from et_envs.movement import DMP

KP, KD = np.array([2.0]), np.array([0.1])
TOY = OnPolicyConfig(
    update="clip",
    steps_per_iteration=400,
    minibatches=4,
    policy_lr=3e-3,
    critic_lr=3e-3,
    init_std=0.5,
    seed=2,
)


class PointMass(gymnasium.Env):
    """1-D point from 0, velocity command: qd = 2 a (a in [-1, 1]), goal g ~ U[-1, 1]; reward
    -|q - g|; 40 steps of 0.05 s, then truncated. Observation (q, qd, g); ``data``,
    ``controlled_qpos`` / ``controlled_qvel`` as a MuJoCo task env exposes them."""

    observation_space = spaces.Box(-np.inf, np.inf, (3,), dtype=np.float64)
    action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float64)
    controlled_qpos = controlled_qvel = slice(0, 1)
    dt = 0.05

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.data = SimpleNamespace(qpos=np.zeros(1), qvel=np.zeros(1))
        self.goal, self.t = self.np_random.uniform(-1.0, 1.0), 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.data.qpos[0], self.data.qvel[0], self.goal])

    def step(self, action):
        self.data.qvel[0] = 2.0 * float(np.clip(action[0], -1.0, 1.0))
        self.data.qpos[0] += self.dt * self.data.qvel[0]
        self.t += 1
        return self._obs(), -abs(self.data.qpos[0] - self.goal), False, self.t >= 40, {}


pytestmark = pytest.mark.usefixtures("one_thread")


def build(config: OnPolicyConfig = TOY) -> OnPolicy:
    return ndp.build(3, 1, PointMass.dt, KP, KD, ndp.NDPConfig(replan_every=5), config)


def greedy_return(learner: OnPolicy) -> float:
    env, total = PointMass(), 0.0
    for seed in range(10):
        obs, _ = env.reset(seed=100 + seed)
        learner.inputs.reset(env)
        for _ in range(40):
            obs, reward, _, _, _ = env.step(learner.act(env, obs))
            total += reward
    return total / 10


def test_the_action_mean_is_the_pd_law_on_the_numpy_dmp_plan():
    learner = build()
    env = PointMass()
    obs, _ = env.reset(seed=0)
    env.data.qpos[:], env.data.qvel[:] = 0.3, -0.2
    learner.inputs.reset(env)
    inputs = [learner.inputs(env, obs)]  # replans here
    plan_q, plan_qd = env.data.qpos.copy(), env.data.qvel.copy()
    env.data.qpos[:], env.data.qvel[:] = 0.35, 0.1  # the state one step later
    inputs.append(learner.inputs(env, obs * 0 + 5.0))  # not a replanning step: obs unused
    np.testing.assert_array_equal(inputs[1][:3], obs)
    with torch.no_grad():
        means = learner.policy(torch.as_tensor(np.stack(inputs), dtype=torch.float32)).mean
        out = learner.policy.net(torch.as_tensor(obs, dtype=torch.float32)[None])[0].double()
    dmp = DMP(dof=1, n_steps=5, dt=PointMass.dt)
    y, yd = dmp.trajectory(plan_q + out[:1].numpy(), out[1:].numpy(), plan_q, plan_qd)
    expected = [
        KP * (y[0] - plan_q) + KD * (yd[0] - plan_qd),
        KP * (y[1] - 0.35) + KD * (yd[1] - 0.1),
    ]
    np.testing.assert_allclose(means.double().numpy(), np.stack(expected), rtol=1e-4, atol=1e-5)


def test_it_replans_every_k_steps_and_at_each_episode_start():
    replanning = ndp.Replanning(obs_dim=3, dof=1, replan_every=5)
    env = PointMass()
    env.reset(seed=0)
    replanning.reset(env)
    rows = [replanning(env, np.full(3, float(t))) for t in range(11)]
    assert [row[0] for row in rows] == [0.0] * 5 + [5.0] * 5 + [10.0]
    assert [int(np.argmax(row[-5:])) for row in rows] == [0, 1, 2, 3, 4] * 2 + [0]
    replanning.reset(env)
    assert replanning(env, np.full(3, 42.0))[0] == 42.0


def test_learns_the_point_mass_task():
    learner = build()
    env = PointMass()
    before = greedy_return(learner)
    # 25 iterations, not 15: the toy's learning speed moves with the CPU's float rounding
    # (AMD EPYC, seeds 2-4: 0.70 / 0.94 / 0.34 of the initial return after 15, 0.38 / 0.28 /
    # 0.13 after 25)
    for _ in range(25):
        learner.train_iteration(env)
    after = greedy_return(learner)
    assert after > 0.6 * before, (before, after)  # returns are negative


def test_a_restored_learner_continues_exactly():
    env = PointMass()
    config = OnPolicyConfig(update="clip", steps_per_iteration=64, minibatches=2, epochs=2, seed=5)
    straight = build(config)
    for _ in range(3):
        straight.train_iteration(env)
    first = build(config)
    first.train_iteration(env)
    resumed = build(config)
    resumed.load_state_dict(first.state_dict())
    for _ in range(2):
        resumed.train_iteration(env)
    assert greedy_return(resumed) == greedy_return(straight)
    for a, b in zip(resumed.policy.parameters(), straight.policy.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_the_trpl_update_is_refused():
    with pytest.raises(ValueError, match="update must be 'clip'"):
        ndp.build(3, 1, 0.05, KP, KD, ndp.NDPConfig(), OnPolicyConfig())
