"""et_envs.movement.DMP against the closed form, and et_agent.movement.TorchDMP against it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from et_agent.movement import TorchDMP
from et_envs.movement import DMP


def test_zero_forcing_is_the_critically_damped_closed_form():
    dmp = DMP(dof=2, n_steps=50, dt=0.02, substeps=200)
    goal, y0 = np.array([0.7, -1.2]), np.array([0.1, 0.4])
    y, yd = dmp.trajectory(goal, np.zeros(dmp.num_weights), y0, np.zeros(2))
    t = dmp.dt * np.arange(1, dmp.n_steps + 1)[:, None]
    a = dmp.alpha_z / (2 * dmp.tau)
    exact = goal + (y0 - goal) * (1 + a * t) * np.exp(-a * t)
    exact_velocity = (goal - y0) * a**2 * t * np.exp(-a * t)
    np.testing.assert_allclose(y, exact, atol=2e-3)
    np.testing.assert_allclose(yd, exact_velocity, atol=2e-2 * np.abs(exact_velocity).max())
    assert np.all(np.abs(y[-1] - goal) < 1e-3 * np.abs(goal - y0))  # converged to the goal


def test_forcing_weights_change_the_path_but_the_goal_is_still_reached():
    dmp = DMP(dof=1, n_steps=250, dt=0.02, duration=1.0)  # 5 tau
    goal, y0 = np.array([1.0]), np.array([0.0])
    free, _ = dmp.trajectory(goal, np.zeros(5), y0, np.zeros(1))
    forced, _ = dmp.trajectory(goal, np.full(5, 50.0), y0, np.zeros(1))
    assert np.max(np.abs(forced[:50] - free[:50])) > 0.1
    np.testing.assert_allclose(forced[-1], goal, atol=1e-2)


def test_torch_dmp_matches_numpy_and_has_gradients():
    dmp = DMP(dof=3, n_steps=7, dt=0.02, n_basis=4)
    rng = np.random.default_rng(0)
    goal, w, y0, yd0 = (rng.normal(size=(2, n)) for n in (3, 12, 3, 3))
    torch_dmp = TorchDMP(dmp, dtype=torch.float64)
    inputs = [torch.tensor(v, requires_grad=True) for v in (goal, w, y0, yd0)]
    y, yd = torch_dmp(*inputs)
    for b in range(2):
        y_np, yd_np = dmp.trajectory(goal[b], w[b], y0[b], yd0[b])
        np.testing.assert_allclose(y[b].detach().numpy(), y_np, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(yd[b].detach().numpy(), yd_np, rtol=1e-12, atol=1e-12)
    (y.sum() + yd.sum()).backward()
    assert all(v.grad is not None and v.grad.abs().sum() > 0 for v in inputs)
    assert torch.autograd.gradcheck(lambda g: torch_dmp(g, *inputs[1:])[0], (inputs[0],))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_steps": 0}, "n_steps must be a positive integer"),
        ({"dt": -1.0}, "dt must be finite and > 0"),
        ({"duration": 0.0}, "duration must be None or finite and > 0"),
    ],
)
def test_bad_dmp_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DMP(**{"dof": 1, "n_steps": 5, "dt": 0.02, **kwargs})


def test_bad_shapes_are_named():
    dmp = DMP(dof=2, n_steps=3, dt=0.02)
    with pytest.raises(ValueError, match="weights must have shape \\(10,\\)"):
        dmp.trajectory(np.zeros(2), np.zeros(3), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="goal must have shape"):
        TorchDMP(dmp)(torch.zeros(1, 3), torch.zeros(1, 10), torch.zeros(1, 2), torch.zeros(1, 2))


def test_the_linear_responses_equal_a_direct_euler_integration():
    dmp = DMP(dof=2, n_steps=6, dt=0.02, n_basis=3, substeps=4)
    rng = np.random.default_rng(1)
    goal, w, y0, yd0 = (
        rng.normal(size=2),
        rng.normal(size=6) * 30,
        rng.normal(size=2),
        rng.normal(size=2),
    )
    tau, h, x = dmp.tau, dmp.dt / dmp.substeps, 1.0
    y, yd, expected = y0.copy(), yd0.copy(), []
    for _ in range(dmp.n_steps):
        for _ in range(dmp.substeps):
            psi = np.exp(-dmp.widths * (x - dmp.centres) ** 2)
            forcing = x * (goal - y0) * (w.reshape(2, 3) @ psi) / psi.sum()
            yd = yd + h * (dmp.alpha_z * (dmp.beta_z * (goal - y) - tau * yd) + forcing) / tau**2
            y = y + h * yd
            x -= h * dmp.alpha_x * x / tau
        expected.append(y.copy())
    np.testing.assert_allclose(dmp.trajectory(goal, w, y0, yd0)[0], np.array(expected), atol=1e-12)
