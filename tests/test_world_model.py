"""Tests for et_agent.world_model: shapes, time patching, learning, gradients, input checks."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from torch import nn

from et_agent.world_model import (
    EncoderBlock,
    ModelBatch,
    Normaliser,
    WorldModel,
    WorldModelConfig,
    fit_step,
    patch_time,
    unpatch_time,
)

SMALL = WorldModelConfig(d_model=32, n_blocks=2, n_heads=2, dim_feedforward=64)

# (context_dim, episode_length, dof, state_dim) of the three tasks.
TASKS = {
    "Reacher5d": (2, 200, 5, 12),
    "BoxPush": (7, 100, 7, 21),
    "HopperJump": (4, 250, 3, 15),
}


def make_batch(
    n: int, context_dim: int, episode_length: int, desired_dim: int, state_dim: int, seed=0
):
    gen = torch.Generator().manual_seed(seed)
    return ModelBatch(
        torch.randn(n, context_dim, generator=gen),
        torch.randn(n, episode_length, desired_dim, generator=gen),
        torch.randn(n, episode_length, state_dim, generator=gen),
        torch.randn(n, generator=gen),
    )


def small_model(episode_length=20, time_patch=1, predict_states=True, **kw) -> WorldModel:
    config = replace(SMALL, time_patch=time_patch, predict_states=predict_states, **kw)
    return WorldModel(
        context_dim=3, episode_length=episode_length, desired_dim=4, state_dim=5, config=config
    )


@pytest.mark.parametrize("k", [1, 2, 5, 10])
@pytest.mark.parametrize("task", sorted(TASKS))
def test_output_shapes_for_every_task_and_time_patch(task, k):
    context_dim, episode_length, dof, state_dim = TASKS[task]
    config = replace(SMALL, time_patch=k)
    model = WorldModel(context_dim, episode_length, 2 * dof, state_dim, config)
    assert model.n_tokens == 1 + math.ceil(episode_length / k)
    batch = make_batch(3, context_dim, episode_length, 2 * dof, state_dim)
    out = model(batch.context, batch.desired)
    assert out.returns.shape == (3,)
    assert out.states.shape == (3, episode_length, state_dim)
    assert model.predict_return(batch.context, batch.desired).shape == (3,)
    assert model.loss(batch).total.shape == ()


def test_paper_sized_model_shapes():
    model = WorldModel(7, 100, 14, 21)
    assert model.config == WorldModelConfig()
    assert len(model.blocks) == 4 and model.pos_embedding.shape == (100, 128)
    batch = make_batch(2, 7, 100, 14, 21)
    out = model(batch.context, batch.desired)
    assert out.returns.shape == (2,) and out.states.shape == (2, 100, 21)


@pytest.mark.parametrize("episode_length,k", [(10, 1), (10, 2), (10, 3), (7, 10), (250, 10)])
def test_patch_time_groups_steps_and_pads_with_last_step(episode_length, k):
    x = torch.randn(2, episode_length, 3)
    patched = patch_time(x, k)
    n_patches = math.ceil(episode_length / k)
    assert patched.shape == (2, n_patches, k * 3)
    steps = patched.reshape(2, n_patches * k, 3)
    torch.testing.assert_close(steps[:, :episode_length], x)
    torch.testing.assert_close(
        steps[:, episode_length:], x[:, -1:].expand_as(steps[:, episode_length:])
    )
    if k > 1:  # step-major within a token
        torch.testing.assert_close(patched[:, 0, 3:6], x[:, 1])
    torch.testing.assert_close(unpatch_time(patched, k, episode_length), x)


def test_encoder_block_matches_torch_transformer_encoder_layer():
    torch.manual_seed(0)
    block = EncoderBlock(SMALL).eval()
    layer = nn.TransformerEncoderLayer(
        SMALL.d_model, SMALL.n_heads, SMALL.dim_feedforward, 0.0, "relu", batch_first=True
    ).eval()
    with torch.no_grad():
        layer.self_attn.in_proj_weight.copy_(block.in_proj.weight)
        layer.self_attn.in_proj_bias.copy_(block.in_proj.bias)
        layer.self_attn.out_proj.load_state_dict(block.out_proj.state_dict())
        for name in ("linear1", "linear2", "norm1", "norm2"):
            getattr(layer, name).load_state_dict(getattr(block, name).state_dict())
        x = torch.randn(3, 11, SMALL.d_model)
        torch.testing.assert_close(block(x), layer(x), atol=1e-5, rtol=1e-5)


def synthetic_dataset(n=32, episode_length=20, seed=0) -> ModelBatch:
    """Episodes whose return and states are known nonlinear functions of (c, tau)."""
    gen = torch.Generator().manual_seed(seed)
    context = torch.rand(n, 3, generator=gen) * 4 - 2
    t = torch.linspace(0, 1, episode_length)
    freq = torch.rand(n, 4, 1, generator=gen) * 3
    desired = torch.sin(freq * t * 6.28 + context[:, :1, None]).transpose(1, 2) * 2 + 1
    states = torch.cat([torch.tanh(desired), desired[..., :1] * context[:, None, 1:2]], dim=-1)
    returns = 50 * torch.sin(desired[:, -1, 0] * context[:, 2]) + 10 * desired.pow(2).mean((1, 2))
    return ModelBatch(context, desired, states, returns)


@pytest.mark.parametrize("k", [1, 3])
def test_overfits_tiny_synthetic_dataset(k):
    torch.manual_seed(0)
    data = synthetic_dataset()
    model = small_model(time_patch=k, max_grad_norm=10.0)
    model.fit_normalisers(*data)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = fit_step(model, optimizer, data)
    for _ in range(200):
        last = fit_step(model, optimizer, data)
    assert last["loss"] < 0.1 * first["loss"]
    assert last["return_loss"] < 0.1 * first["return_loss"]
    assert math.isfinite(last["grad_norm"])


def test_gradients_flow_from_predicted_return_to_trajectory_and_context():
    model = small_model(episode_length=21, time_patch=5)
    model.fit_normalisers(*synthetic_dataset(episode_length=21))
    model.requires_grad_(False)
    batch = synthetic_dataset(n=4, episode_length=21, seed=1)
    context = batch.context.clone().requires_grad_(True)
    desired = batch.desired.clone().requires_grad_(True)
    model.predict_return(context, desired).sum().backward()
    assert (context.grad.abs().sum(-1) > 0).all()
    assert (desired.grad.abs().sum(-1) > 0).all()  # every time step of every episode


def test_predict_return_is_denormalised_forward():
    model = small_model()
    data = synthetic_dataset()
    model.fit_normalisers(*data)
    normalised = model(data.context, data.desired).returns
    expected = normalised * model.return_norm.std + model.return_norm.mean
    torch.testing.assert_close(model.predict_return(data.context, data.desired), expected)
    assert model.return_norm.std > 1.0  # returns are not left in raw units


def test_return_only_ablation_has_no_state_head():
    model = small_model(predict_states=False)
    assert not hasattr(model, "state_head") and not hasattr(model, "state_norm")
    data = synthetic_dataset()
    model.fit_normalisers(data.context, data.desired, None, data.returns)
    assert model(data.context, data.desired).states is None
    losses = model.loss(data._replace(states=None))
    assert losses.states == 0 and losses.total == losses.returns
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    assert fit_step(model, optimizer, data._replace(states=None))["state_loss"] == 0.0


def test_state_loss_weight_scales_state_term():
    data = synthetic_dataset(n=4)
    torch.manual_seed(0)
    plain = small_model()
    torch.manual_seed(0)
    weighted = small_model(state_loss_weight=20.0)
    a, b = plain.loss(data), weighted.loss(data)
    torch.testing.assert_close(b.total, a.returns + 20.0 * a.states)


def test_fit_step_clips_gradient_norm():
    model = small_model(max_grad_norm=1e-3)
    data = synthetic_dataset(n=4)
    before = [p.detach().clone() for p in model.parameters()]
    stats = fit_step(model, torch.optim.SGD(model.parameters(), lr=1.0), data)
    step = torch.cat([(p - q).flatten() for p, q in zip(model.parameters(), before, strict=True)])
    assert stats["grad_norm"] > 1e-3
    assert step.norm() <= 1e-3 * (1 + 1e-4)
    assert set(stats) == {"loss", "return_loss", "state_loss", "grad_norm"}


def test_normaliser_round_trip_and_buffers():
    data = torch.randn(50, 7, 3) * torch.tensor([1.0, 10.0, 0.0]) + torch.tensor([5.0, -2.0, 3.0])
    norm = Normaliser((3,)).fit(data)
    y = norm(data)
    torch.testing.assert_close(y[..., :2].mean((0, 1)), torch.zeros(2), atol=1e-5, rtol=0)
    torch.testing.assert_close(y[..., :2].std((0, 1), correction=0), torch.ones(2))
    assert norm.std[2] == 1.0 and (y[..., 2] == 0).all()  # constant feature: shifted only
    torch.testing.assert_close(norm.inverse(y), data)
    restored = Normaliser((3,))
    restored.load_state_dict(norm.state_dict())
    torch.testing.assert_close(restored(data), y)
    scalar = Normaliser().fit(torch.tensor([1.0, 3.0]))
    assert scalar.mean == 2.0 and scalar.std == 1.0
    torch.testing.assert_close(Normaliser((3,))(data), data)  # unfitted: identity


def test_normaliser_rejects_bad_data():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        Normaliser((3,)).fit(torch.zeros(5, 4))
    with pytest.raises(ValueError, match="NaN"):
        Normaliser((1,)).fit(torch.tensor([[0.0], [math.nan]]))
    with pytest.raises(ValueError, match="at least one sample"):
        Normaliser((3,)).fit(torch.zeros(3))


def test_model_normalisers_are_saved_in_state_dict():
    model = small_model()
    model.fit_normalisers(*synthetic_dataset())
    clone = small_model()
    clone.load_state_dict(model.state_dict())
    data = synthetic_dataset(n=2, seed=3)
    torch.testing.assert_close(
        clone.predict_return(data.context, data.desired),
        model.predict_return(data.context, data.desired),
    )


@pytest.mark.parametrize(
    "field,value,pattern",
    [
        ("desired", torch.zeros(2, 19, 4), r"desired must have shape \(B, 20, 4\)"),
        ("desired", torch.zeros(2, 20, 5), r"desired must have shape \(B, 20, 4\)"),
        ("desired", torch.zeros(20, 4), r"desired must have shape \(B, 20, 4\)"),
        ("context", torch.zeros(2, 2), r"context must have shape \(B, 3\)"),
        ("context", torch.zeros(3, 3), r"context must have shape \(B, 3\) .* with B = 2"),
        ("returns", torch.zeros(2, 1), r"returns must have shape \(B,\)"),
        ("states", torch.zeros(2, 20, 4), r"states must have shape \(B, 20, 5\)"),
        ("states", None, "states is required"),
        ("desired", torch.full((2, 20, 4), math.nan), "desired contains NaN or inf"),
        ("context", torch.tensor([[0.0, math.inf, 0.0]] * 2), "context contains NaN or inf"),
        ("returns", torch.tensor([0.0, math.nan]), "returns contains NaN or inf"),
    ],
)
def test_bad_inputs_raise_value_error_naming_expected_shape(field, value, pattern):
    model = small_model()
    batch = make_batch(2, 3, 20, 4, 5)._replace(**{field: value})
    with pytest.raises(ValueError, match=pattern):
        model.loss(batch)


def test_forward_rejects_wrong_dtype_and_non_tensor():
    model = small_model()
    batch = make_batch(2, 3, 20, 4, 5)
    with pytest.raises(TypeError, match="dtype"):
        model(batch.context.double(), batch.desired.double())
    with pytest.raises(TypeError, match="torch.Tensor"):
        model(batch.context, batch.desired.numpy())


@pytest.mark.parametrize(
    "kwargs,pattern",
    [
        ({"n_heads": 3}, "must divide d_model"),
        ({"time_patch": 0}, "time_patch must be a positive int"),
        ({"activation": "sigmoid"}, r"activation must be one of \['gelu', 'relu', 'tanh'\]"),
        ({"dropout": 1.0}, "dropout"),
        ({"max_grad_norm": 0.0}, "max_grad_norm"),
        ({"state_loss_weight": -1.0}, "state_loss_weight"),
    ],
)
def test_config_rejects_bad_values(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        WorldModelConfig(**kwargs)


def test_model_rejects_bad_dims():
    with pytest.raises(ValueError, match="episode_length must be a positive int"):
        WorldModel(2, 0, 10, 12)


# -- the "state-reward" return head -------------------------------------------------------


def final_distance_return(context: torch.Tensor, desired, states: torch.Tensor) -> dict:
    """A reacher-like final reward on the states, ``-50 |e_{T-1}[:2] - c[:2]|``, and a term
    ``"last_state"`` that is 0 at the zero state."""
    return {
        "final_distance": -50
        * torch.linalg.vector_norm(states[:, -2, :2] - context[:, :2], dim=-1),
        "last_state": states[:, -1, 2] * 0.0,
    }


def total(terms: dict) -> torch.Tensor:
    return sum(terms.values())


def distance_dataset(n: int, seed: int) -> ModelBatch:
    """Episodes whose states are a pointwise function of ``tau`` and whose return is
    :func:`final_distance_return` of them plus a small smooth residual."""
    data = synthetic_dataset(n=n, seed=seed)
    residual = data.desired.pow(2).mean((1, 2))
    returns = total(final_distance_return(data.context, data.desired, data.states)) + residual
    assert residual.std() < 0.1 * returns.std()
    return data._replace(returns=returns)


def state_reward_model(**kw) -> WorldModel:
    return WorldModel(
        3, 20, 4, 5, replace(SMALL, return_head="state-reward", **kw), final_distance_return
    )


def test_state_reward_head_predicts_held_out_returns_the_learned_head_cannot():
    train, held_out = distance_dataset(32, seed=0), distance_dataset(256, seed=1)
    errors = {}
    for name, build in (("learned", small_model), ("state-reward", state_reward_model)):
        torch.manual_seed(0)
        model = build(max_grad_norm=10.0)
        model.fit_normalisers(*train)
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
        for _ in range(300):
            fit_step(model, optimizer, train)
        model.eval()
        predicted = model.predict_return(held_out.context, held_out.desired)
        errors[name] = (predicted - held_out.returns).abs().mean().item()
    assert errors["state-reward"] < 0.5 * errors["learned"], errors


def test_state_reward_head_trains_the_residual_and_adds_the_state_return():
    data = distance_dataset(32, seed=0)
    model = state_reward_model()
    model.fit_normalisers(*data)
    residual = data.returns - total(final_distance_return(data.context, data.desired, data.states))
    torch.testing.assert_close(model.residual_norm.mean, residual.mean())
    # the return head's output is read as the residual: zero it, and R_hat is the function of
    # the predicted states plus the residual's mean
    nn.init.zeros_(model.return_over_tokens.weight)
    nn.init.zeros_(model.return_over_tokens.bias)
    model.eval()
    states = model.state_norm.inverse(model(data.context, data.desired).states)
    expected = total(final_distance_return(data.context, data.desired, states)) + residual.mean()
    predicted = model.predict_return(data.context, data.desired)
    torch.testing.assert_close(predicted, expected)
    torch.testing.assert_close(
        model.predict_return(data.context, data.desired, normalised=True),
        model.return_norm(expected),
    )
    torch.testing.assert_close(
        model(data.context, data.desired).returns, model.return_norm(expected)
    )


def test_state_reward_gradient_reaches_the_trajectory_through_the_predicted_states():
    data = distance_dataset(8, seed=0)
    gradients = {}
    for name, model in (("learned", small_model()), ("state-reward", state_reward_model())):
        model.fit_normalisers(*data)
        nn.init.zeros_(model.return_over_tokens.weight)  # no path through the return head
        model.requires_grad_(False)
        desired = data.desired.clone().requires_grad_(True)
        model.predict_return(data.context, desired).sum().backward()
        gradients[name] = desired.grad.abs().sum()
    assert gradients["learned"] == 0
    assert gradients["state-reward"] > 0


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"predict_states": False}, "predict_states=True"),
        ({"architecture": "mlp-trajectory"}, 'architecture="transformer"'),
        ({"return_head": "states"}, "return_head must be one of"),
    ],
)
def test_config_refuses_a_state_reward_head_without_predicted_states(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        WorldModelConfig(**{"return_head": "state-reward", **kwargs})


def test_model_needs_a_state_return_exactly_with_the_state_reward_head():
    with pytest.raises(ValueError, match="state_return function is needed.*not given"):
        WorldModel(3, 20, 4, 5, replace(SMALL, return_head="state-reward"))
    with pytest.raises(ValueError, match="state_return function is needed.*given"):
        WorldModel(3, 20, 4, 5, SMALL, final_distance_return)


def test_an_excluded_state_return_term_is_left_to_the_residual():
    data = distance_dataset(32, seed=0)
    model = state_reward_model(state_return_excluded=("final_distance",))
    model.fit_normalisers(*data)
    torch.testing.assert_close(model.residual_norm.mean, data.returns.mean())  # all of R


def test_the_excluded_terms_must_be_terms_of_the_state_return():
    with pytest.raises(
        ValueError, match=r"names \['speed'\].*its terms: \['final_distance', 'last_state'\]"
    ):
        state_reward_model(state_return_excluded=("speed",))
    with pytest.raises(ValueError, match="must return a dict of named"):
        WorldModel(
            3, 20, 4, 5, replace(SMALL, return_head="state-reward"), lambda c, d, e: e[:, -1, 0]
        )
    with pytest.raises(ValueError, match='needs return_head="state-reward"'):
        WorldModelConfig(state_return_excluded=("final_distance",))
