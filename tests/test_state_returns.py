"""Tests for benchmarks.methods.state_returns: on real episodes each task's state return is its
return less exactly the terms it leaves out; the harness's ``et`` trains with it."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
import torch
from tiny import reacher_run

from benchmarks.executors import run_sweep
from benchmarks.methods import get_method
from benchmarks.methods.state_returns import STATE_RETURN_TERMS, state_return
from benchmarks.tasks import TASKS, get_task
from benchmarks.tools.state_return_terms import term_table
from et_envs.tasks import box_push, hopper_jump, reacher5d
from et_envs.tasks.hopper_jump import hopper_jump_reward_terms


def action_costs(info) -> float:
    return float((info["actions"] ** 2).sum())


def left_out(task: str, info) -> float:
    """The return terms the task's state return leaves to the learned residual."""
    if task == "Reacher5d-sparse":
        return -action_costs(info)
    if task == "Reacher5d-dense":
        tip_to_goal = info["initial_state"][reacher5d.TIP] - info["context"]
        return -float(np.linalg.norm(tip_to_goal)) - action_costs(info)
    if task.startswith("BoxPush"):
        params = box_push.BoxPushRewardParams()
        weight = (
            params.dense_energy_weight if task == "BoxPush-dense" else params.sparse_energy_weight
        )
        return -weight * params.action_scale**2 * action_costs(info)
    params = hopper_jump.HopperJumpRewardParams()
    if task == "HopperJump-markov":
        _, healthy_weight = params.variant_weights("markov")
        healthy = hopper_jump_reward_terms(
            np.vstack([info["initial_state"], info["states"]]),
            info["actions"],
            np.array([info["context"][3], 0.0, 0.0]),
            np.zeros(len(info["actions"]), bool),
            "markov",
        )["healthy"]
        return -params.ctrl_cost_weight * action_costs(info) + healthy_weight * healthy.sum()
    _, healthy_weight = params.variant_weights("nonmarkov")
    contact = info["contact_dist"]
    contact_term = params.missing_contact_dist if contact < 0 else contact
    return (
        -params.ctrl_cost_weight * action_costs(info)
        - params.contact_weight * contact_term
        + healthy_weight * info["healthy"]
    )


@pytest.mark.filterwarnings("ignore:.*Box observation space maximum and minimum:UserWarning")
@pytest.mark.parametrize("task", sorted(STATE_RETURN_TERMS))
def test_state_return_is_the_return_less_the_terms_it_leaves_out(task):
    env = gymnasium.make(get_task(task).episodic_id)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    function = state_return(task)
    for _ in range(3):
        context, _ = env.reset()
        weights = rng.normal(0.0, 1.0, env.action_space.shape).astype(np.float32)
        _, episode_return, _, _, info = env.step(weights)
        assert not info["unstable"]
        states = torch.tensor(info["states"][None], requires_grad=True)
        terms = function(
            torch.tensor(context[None]), torch.tensor(info["desired_trajectory"][None]), states
        )
        value = sum(terms.values())
        assert value.shape == (1,)
        np.testing.assert_allclose(
            episode_return - value.item(), left_out(task, info), rtol=1e-9, atol=1e-7
        )
        value.sum().backward()  # differentiable in the states, and finite
        assert torch.isfinite(states.grad).all() and states.grad.abs().sum() > 0
    env.close()


def test_every_task_of_the_suite_has_a_state_return_and_another_name_is_refused():
    assert sorted(STATE_RETURN_TERMS) == sorted(TASKS)
    with pytest.raises(ValueError, match=r"not available on 'Reacher7d'.*HopperJump-nonmarkov"):
        state_return("Reacher7d")


TINY_STATE_REWARD = (
    ("batch_size", 4),
    ("n_pretrain", 2),
    ("n_seed", 4),
    (
        "model",
        {
            "d_model": 32,
            "n_blocks": 1,
            "n_heads": 2,
            "dim_feedforward": 64,
            "time_patch": 10,
            "return_head": "state-reward",
        },
    ),
    ("policy", {"hidden_sizes": [16, 16]}),
)


@pytest.mark.slow
@pytest.mark.usefixtures("no_git")
def test_the_harness_trains_et_with_a_state_reward_head(tmp_path):
    spec = reacher_run("et", 1200, 400, TINY_STATE_REWARD)
    outcomes = run_sweep([spec], tmp_path, workers=1, echo=lambda s: None)
    assert [o.status for o in outcomes] == ["done"], outcomes[0].message
    run_dir = spec.run_dir(tmp_path)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["method"]["model"]["return_head"] == "state-reward"
    # the term-by-term diagnosis of its model reads the checkpoint
    lines = term_table(run_dir, episodes=4)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines if line.startswith("| ")}
    assert {"final_distance", "final_velocity", "state return", "R_hat against R"} <= set(rows)
    assert "the newest 4 of 6 episodes" in lines[0]
    # without it the resolved config is what it was before the option existed (old runs resume)
    plain = reacher_run("et", 1200, 400, (("n_seed", 4),))
    assert "return_head" not in get_method("et").resolve(plain)["model"]


@pytest.mark.slow
@pytest.mark.usefixtures("no_git")
def test_the_term_tool_refuses_a_run_without_a_state_reward_head(tmp_path):
    spec = reacher_run("et", 1200, 400, tuple(p for p in TINY_STATE_REWARD if p[0] != "model"))
    assert run_sweep([spec], tmp_path, workers=1, echo=lambda s: None)[0].status == "done"
    with pytest.raises(ValueError, match='return head is .learned., not "state-reward"'):
        term_table(spec.run_dir(tmp_path), episodes=4)
