"""The NumPy ProMP and PD controller of et_envs.movement."""

import numpy as np
import pytest

from et_envs.movement import PDController, ProMP
from tests.reference import DATA, FILES, SHARED, load_reference

TASK_PROMPS = {
    "Reacher5d": dict(dof=5, T=200, dt=0.02, bandwidth_factor=3.0),
    "HopperJump": dict(dof=3, T=250, dt=0.008, bandwidth_factor=3.0),
    "BoxPush": dict(dof=7, T=100, dt=0.02, bandwidth_factor=2.0),
}


def reference_cases():
    data = load_reference("promp_reference.json")["tasks"]
    return [(task, case) for task, cases in data.items() for case in cases]


@pytest.mark.parametrize("name", FILES)
def test_the_shipped_fixtures_equal_the_projects_reference(name):
    """tests/data/ holds copies of shared/reference/; compared wherever that is beside us."""
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} is not beside this checkout (the copy in tests/data is used)")
    assert (DATA / name).read_bytes() == (SHARED / name).read_bytes()


def test_positions_match_reference_suite():
    for task, case in reference_cases():
        promp = ProMP(**TASK_PROMPS[task])
        q, qd = promp.trajectory(np.array(case["W"]).reshape(-1), np.array(case["q0"]))
        np.testing.assert_allclose(q, np.array(case["pos"]), atol=1e-6, err_msg=task)
        # The reference uses a forward finite difference; ours is analytic: a few percent.
        vel = np.array(case["vel"])
        assert np.abs(qd - vel).max() <= 0.06 * np.abs(vel).max(), task


@pytest.mark.parametrize("task", TASK_PROMPS)
def test_zero_weights_give_q0_and_zero_velocity(task):
    promp = ProMP(**TASK_PROMPS[task])
    q0 = np.linspace(-1, 1, promp.dof)
    q, qd = promp.trajectory(np.zeros(promp.num_weights), q0)
    assert q.shape == qd.shape == (promp.T, promp.dof)
    np.testing.assert_array_equal(q, np.broadcast_to(q0, q.shape))
    np.testing.assert_array_equal(qd, 0.0)


@pytest.mark.parametrize("task", TASK_PROMPS)
def test_analytic_velocity_matches_finite_difference(task):
    cfg = TASK_PROMPS[task]
    fine = ProMP(**{**cfg, "T": cfg["T"] * 10, "dt": cfg["dt"] / 10})
    w = np.random.default_rng(0).normal(size=fine.num_weights)
    q, qd = fine.trajectory(w, np.zeros(fine.dof))
    central = (q[2:] - q[:-2]) / (2 * fine.dt)
    rel = np.abs(central - qd[1:-1]).max() / np.abs(qd).max()
    assert rel < 1e-3


def test_weight_layout_is_joint_major():
    promp = ProMP(dof=2, T=10, dt=0.1, n_basis=3)
    w = np.zeros(6)
    w[3 + 1] = 1.0  # joint 1, learned basis 1
    q, _ = promp.trajectory(w, np.zeros(2))
    np.testing.assert_array_equal(q[:, 0], 0.0)
    np.testing.assert_allclose(q[:, 1], promp.basis_pos[:, 1])


def test_basis_is_normalised_with_zero_start_removed():
    promp = ProMP(dof=1, T=50, dt=0.02, n_basis=5, n_zero=1)
    assert promp.basis_pos.shape == (50, 5)
    # the full normalised basis sums to 1; without the zero-start column the sum is < 1
    assert (promp.basis_pos.sum(axis=1) < 1).all()
    assert promp.basis_pos[-1].sum() > 0.99
    assert not promp.basis_pos.flags.writeable


def test_options_change_the_basis():
    base = ProMP(dof=1, T=40, dt=0.05)
    assert ProMP(dof=1, T=40, dt=0.05, n_basis=8).basis_pos.shape == (40, 8)
    wide = ProMP(dof=1, T=40, dt=0.05, bandwidth_factor=1.0)
    assert not np.allclose(wide.basis_pos, base.basis_pos)
    scaled = ProMP(dof=1, T=40, dt=0.05, weight_scale=2.0)
    np.testing.assert_allclose(scaled.basis_pos, 2 * base.basis_pos)
    half = ProMP(dof=1, T=40, dt=0.05, duration=1.0)
    np.testing.assert_array_equal(half.basis_vel[20:], 0.0)  # phase saturates after 1 s
    np.testing.assert_allclose(half.basis_pos[20:], np.tile(half.basis_pos[19], (20, 1)))


@pytest.mark.parametrize(
    "w, match",
    [(np.zeros(4), r"shape \(5,\)"), (np.full(5, np.nan), "NaN"), (np.full(5, np.inf), "inf")],
)
def test_bad_weights_raise(w, match):
    with pytest.raises(ValueError, match=match):
        ProMP(dof=1, T=10, dt=0.1).trajectory(w, np.zeros(1))


@pytest.mark.parametrize(
    "kwargs", [dict(dof=0), dict(T=-1), dict(dt=0.0), dict(n_basis=1, n_zero=0)]
)
def test_bad_configuration_raises(kwargs):
    with pytest.raises(ValueError):
        ProMP(**{"dof": 1, "T": 10, "dt": 0.1, **kwargs})


def test_pd_controller_law_and_clipping():
    pd = PDController(kp=[1.0, 2.0], kd=[0.1, 0.1], low=[-1, -1], high=[1, 1])
    a = pd(np.array([0.5, 1.0]), np.array([1.0, 0.0]), np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(a, [0.6, 1.0])  # second joint clipped from 2.0


def test_pd_controller_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="shape"):
        PDController(kp=[1.0, 2.0], kd=[0.1], low=[-1, -1], high=[1, 1])
