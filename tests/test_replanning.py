"""Replanning segments: each step is the next ProDMP plan, equal to stepping the step env."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from et_envs.movement import ProDMP
from et_envs.registration import REPLANNING_PRESETS
from et_envs.replanning import ReplanningEnv, make_episodic_env

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

#: (step id, make kwargs): the reference's BoxPush case, a plan count that does not divide T
#: (the last plan runs to T) and a sparse reward whose observation carries the time.
CASES = {
    "BoxPush-dense": REPLANNING_PRESETS["BoxPush"],
    "HopperJump-nonmarkov": dict(mp="prodmp", replan_every=100, max_plans=2),
    "Reacher5d-sparse": dict(mp="prodmp", replan_every=30),
}
#: (start, stop) of each plan
SEGMENTS = {
    "BoxPush-dense": [(0, 25), (25, 50), (50, 75), (75, 100)],
    "HopperJump-nonmarkov": [(0, 100), (100, 250)],
    "Reacher5d-sparse": [
        (0, 30),
        (30, 60),
        (60, 90),
        (90, 120),
        (120, 150),
        (150, 180),
        (180, 200),
    ],
}


def make(task, **kwargs):
    return gymnasium.make(f"ET/{task}-episodic-v0", **{**CASES[task], **kwargs})


def run_episode(env, seed):
    """Reset with ``seed`` and play random plans to the end; the reset and every step's output."""
    reset = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    steps = []
    while not steps or not (steps[-1][2] or steps[-1][3]):
        steps.append(env.step(rng.normal(scale=0.3, size=env.action_space.shape)))
    return reset, steps


@pytest.mark.parametrize("task", CASES)
def test_segments_equal_stepping_the_step_env(task):
    env = make(task)
    (obs, reset_info), steps = run_episode(env, seed=3)
    step_env = gymnasium.make(f"ET/{task}-v0")
    step_obs, _ = step_env.reset(options={"context": reset_info["context"]})
    np.testing.assert_array_equal(obs, step_obs)
    assert [(i["start_step"], i["start_step"] + i["n_steps"]) for *_, i in steps] == SEGMENTS[task]
    for plan, (obs, reward, terminated, truncated, info) in enumerate(steps):
        assert info["plan"] == plan and not info["unstable"]
        rewards = []
        for action in info["actions"]:
            step_obs, step_reward, step_terminated, step_truncated, step_info = step_env.step(
                action
            )
            rewards.append(step_reward)
        np.testing.assert_array_equal(obs, step_obs)
        np.testing.assert_array_equal(np.array(rewards), info["step_rewards"])
        assert reward == pytest.approx(sum(rewards), rel=1e-12, abs=1e-12)
        start, stop = info["start_step"], info["start_step"] + info["n_steps"]
        np.testing.assert_array_equal(
            step_env.unwrapped._states[start + 1 : stop + 1], info["states"]
        )
        np.testing.assert_array_equal(step_env.unwrapped._states[start], info["initial_state"])
        assert (terminated, truncated) == (step_terminated, step_truncated)
        for key, value in step_info.items():  # cumulative metrics may differ in the last bit
            assert info[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    assert "is_success" not in steps[0][4] or task != "BoxPush-dense"
    assert ("is_success" in steps[-1][4]) == (task == "BoxPush-dense")


@pytest.mark.parametrize("task", CASES)
def test_each_plan_starts_from_the_previous_desired_state(task):
    env = make(task)
    (_, _), steps = run_episode(env, seed=4)
    mp: ProDMP = env.unwrapped.mp
    dof = mp.dof
    for previous, current in zip(steps, steps[1:], strict=False):
        before, info = previous[4], current[4]
        np.testing.assert_array_equal(
            info["initial_position"], before["desired_trajectory"][-1, :dof]
        )
        np.testing.assert_array_equal(
            info["initial_velocity"], before["desired_trajectory"][-1, dof:]
        )
    rng = np.random.default_rng(4)
    for *_, info in steps:
        start = info["start_step"]
        w = rng.normal(scale=0.3, size=env.action_space.shape)
        q, qd = mp.trajectory(
            w, info["initial_position"], info["initial_velocity"], start, start + info["n_steps"]
        )
        np.testing.assert_array_equal(info["desired_trajectory"], np.concatenate([q, qd], axis=1))


def test_first_plan_starts_from_the_measured_state_and_equal_plans_continue_one_plan():
    env = make("BoxPush-dense")
    env.reset(seed=5)
    task_env = env.unwrapped.task_env
    q0 = task_env.data.qpos[task_env.controlled_qpos].copy()
    qd0 = task_env.data.qvel[task_env.controlled_qvel].copy()
    w = np.random.default_rng(5).normal(scale=0.3, size=35)
    desired = [env.step(w)[4] for _ in range(4)]
    np.testing.assert_array_equal(desired[0]["initial_position"], q0)
    np.testing.assert_array_equal(desired[0]["initial_velocity"], qd0)
    # replanning with the same weights from the plan's own state continues that plan
    q, qd = env.unwrapped.mp.trajectory(w, q0, qd0)
    whole = np.concatenate([info["desired_trajectory"] for info in desired])
    np.testing.assert_allclose(whole, np.concatenate([q, qd], axis=1), rtol=0, atol=1e-9)


def test_episode_ends_after_T_steps_and_needs_reset():
    env = make("BoxPush-dense").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(35))
    (_, _), steps = run_episode(env, seed=6)
    assert len(steps) == 4 and sum(i["n_steps"] for *_, i in steps) == 100
    assert not any(s[2] or s[3] for s in steps[:-1])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(35))
    with pytest.raises(RuntimeError, match="ended"):
        env.task_env.step(np.zeros(7))  # the step env knows its episode ended too
    env.reset(seed=6)
    env.step(np.zeros(35))


def test_same_seed_same_segments():
    results = [run_episode(make("Reacher5d-sparse"), seed=7) for _ in range(2)]
    for a, b in zip(results[0][1], results[1][1], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
        np.testing.assert_array_equal(a[4]["states"], b[4]["states"])


def test_spaces_and_env_checker():
    env = make("BoxPush-dense")
    assert env.action_space.shape == (35,)
    assert env.observation_space == env.unwrapped.task_env.observation_space
    check_env(make("HopperJump-nonmarkov").unwrapped)


def test_bad_options_raise():
    box = "ET/BoxPush-dense-episodic-v0"
    for kwargs, match in (
        (dict(replan_every=0), r"replan_every must be an integer in \[1, T = 100\]"),
        (dict(replan_every=101), "replan_every"),
        (dict(replan_every=2.5), "replan_every"),
        (dict(replan_every=25, max_plans=0), "max_plans must be a positive integer"),
        (dict(replan_every=25, mp="promp"), "replanning needs mp='prodmp'"),
        (dict(max_plans=4), "max_plans=4 needs replan_every"),
    ):
        with pytest.raises(ValueError, match=match):
            gymnasium.make(box, **kwargs)
    env = gymnasium.make(box, mp="prodmp", replan_every=25)  # mp defaults to prodmp
    assert isinstance(env.unwrapped, ReplanningEnv) and env.unwrapped.max_plans is None
    assert not isinstance(make_episodic_env(env.unwrapped.task_env.__class__), ReplanningEnv)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"MP weights must have shape \(42,\)"):
        env.step(np.zeros(35))


def test_rgb_array_list_renders_every_segment():
    env = make(
        "Reacher5d-sparse", render_mode="rgb_array_list", render_every=50, width=32, height=24
    )
    env.reset(seed=0)
    env.step(np.zeros(30))
    assert len(env.render()) == 1  # t = 0
    while True:
        *_, terminated, truncated, _ = env.step(np.zeros(30))
        if terminated or truncated:
            break
    frames = env.render()
    assert len(frames) == 3 + 1 and frames[0].shape == (24, 32, 3)  # t = 50, 100, 150 + final
