"""The Episode Transformer world model ``g_phi(c, tau) -> (R_hat, e_hat)`` (paper §3.1).

Shapes (``B`` batch, ``T`` horizon in control steps, ``k`` time patch):

- context ``c``: ``(B, d_c)``; desired trajectory ``tau``: ``(B, T, d_s)`` with ``d_s = 2 * dof``
  (joint positions, then joint velocities); recorded environment states ``e``: ``(B, T, d_e)``;
  episode returns ``R``: ``(B,)``.

Architecture: the desired trajectory is cut into ``P = ceil(T / k)`` tokens of ``k`` consecutive
steps (see :func:`patch_time`), each linearly projected to ``d_model``; a learned positional
embedding (one vector per token) is added and the sum layer-normalised; the linearly projected
context is prepended as token 0. The ``1 + P`` tokens pass through an encoder-only,
non-autoregressive post-LN transformer (no causal mask). Two heads read its output:

- return head: a per-token hidden layer of width ``d_model``, a per-token linear map to one
  number (aggregation over the model dimension), then a linear map over the ``1 + P`` tokens
  to a scalar (aggregation over the sequence);
- state head (optional, ``predict_states``): a two-layer MLP on each trajectory token that
  predicts its ``k`` steps of ``e``, unpatched back to ``(B, T, d_e)``.

Units: the model works in normalised units. :class:`Normaliser` buffers, fitted once from data
with :meth:`WorldModel.fit_normalisers`, standardise ``c``, ``tau``, ``e`` and ``R`` per feature,
so losses are comparable across tasks. :meth:`WorldModel.forward` takes raw inputs and returns
normalised predictions; :meth:`WorldModel.predict_return` returns ``R_hat`` in return units and
is differentiable with respect to ``c`` and ``tau`` (the policy update backpropagates through it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from et_agent.modules import ACTIVATIONS, Activation, Normaliser, mlp


@dataclass(frozen=True)
class WorldModelConfig:
    """Hyperparameters of the world model (defaults: the paper's Table 1, ``k = 1``).

    Attributes:
        d_model: token width ("model hidden size").
        n_blocks: transformer encoder blocks ``N``.
        n_heads: attention heads ``h``; must divide ``d_model``.
        dim_feedforward: hidden width of each block's feed-forward layer (the paper does not
            state it; ``4 * d_model`` as in Vaswani et al.).
        dropout: dropout probability in the encoder blocks (attention weights and residuals).
        activation: ``"relu"`` or ``"gelu"``, used in the blocks and in both heads.
        time_patch: ``k``, consecutive desired-trajectory steps per token (1 is the paper).
        predict_states: build the state head; ``False`` is the "return only" ablation.
        state_loss_weight: weight of the state term in :meth:`WorldModel.loss`. That term is a
            mean over time steps; ``state_loss_weight = T`` gives the literal sum over time of
            the paper's Eq. 4.
        max_grad_norm: clip the model gradient to this global L2 norm in :func:`fit_step`;
            ``None`` disables clipping.
    """

    d_model: int = 128
    n_blocks: int = 4
    n_heads: int = 4
    dim_feedforward: int = 512
    dropout: float = 0.0
    activation: Activation = "relu"
    time_patch: int = 1
    predict_states: bool = True
    state_loss_weight: float = 1.0
    max_grad_norm: float | None = None

    def __post_init__(self) -> None:
        for name in ("d_model", "n_blocks", "n_heads", "dim_feedforward", "time_patch"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"WorldModelConfig.{name} must be a positive int, got {value!r}")
        if self.d_model % self.n_heads:
            raise ValueError(
                f"WorldModelConfig.n_heads ({self.n_heads}) must divide d_model ({self.d_model})"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"WorldModelConfig.dropout must be in [0, 1), got {self.dropout!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"WorldModelConfig.activation must be one of {sorted(ACTIVATIONS)}, "
                f"got {self.activation!r}"
            )
        if not self.state_loss_weight >= 0.0:
            raise ValueError(
                f"WorldModelConfig.state_loss_weight must be >= 0, got {self.state_loss_weight!r}"
            )
        if self.max_grad_norm is not None and not self.max_grad_norm > 0.0:
            raise ValueError(
                f"WorldModelConfig.max_grad_norm must be > 0 or None, got {self.max_grad_norm!r}"
            )


class ModelBatch(NamedTuple):
    """A batch of recorded episodes; any object with these four attributes will do.

    Attributes:
        context: ``(B, d_c)`` contexts.
        desired: ``(B, T, d_s)`` desired trajectories (positions, then velocities).
        states: ``(B, T, d_e)`` recorded environment states; may be ``None`` when the model
            has no state head.
        returns: ``(B,)`` episode returns, in return units.
    """

    context: Tensor
    desired: Tensor
    states: Tensor | None
    returns: Tensor


class WorldModelOutput(NamedTuple):
    """Predictions in normalised units: ``returns`` ``(B,)``, ``states`` ``(B, T, d_e)`` or None."""

    returns: Tensor
    states: Tensor | None


class ModelLoss(NamedTuple):
    """Scalar losses: ``total = returns + state_loss_weight * states`` (``states`` 0 if unused)."""

    total: Tensor
    returns: Tensor
    states: Tensor


def patch_time(x: Tensor, k: int) -> Tensor:
    """Group ``k`` consecutive steps per token: ``(B, T, d) -> (B, ceil(T / k), k * d)``.

    If ``k`` does not divide ``T`` the sequence is padded at the end by repeating its last step.
    Token ``j`` holds steps ``j*k .. j*k + k - 1`` concatenated step-major.
    """
    batch, horizon, dim = x.shape
    pad = -horizon % k
    if pad:
        x = torch.cat([x, x[:, -1:].expand(batch, pad, dim)], dim=1)
    return x.reshape(batch, (horizon + pad) // k, k * dim)


def unpatch_time(x: Tensor, k: int, horizon: int) -> Tensor:
    """Inverse of :func:`patch_time`: ``(B, P, k * d) -> (B, horizon, d)``, padding dropped."""
    batch, n_patches, width = x.shape
    return x.reshape(batch, n_patches * k, width // k)[:, :horizon]


class EncoderBlock(nn.Module):
    """Post-LN transformer encoder block, no mask; the math of ``nn.TransformerEncoderLayer``.

    Written out because it measured 15-20% faster on 2 CPU cores for forward+backward of the
    paper-sized model with ``batch_first`` inputs (``nn.MultiheadAttention`` transposes to
    sequence-first internally and its fast path applies only without autograd). Parameter
    names mirror the torch layer's (``in_proj``, ``out_proj``, ``linear1``, ``linear2``,
    ``norm1``, ``norm2``).
    """

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        d = config.d_model
        self.n_heads = config.n_heads
        self.dropout = config.dropout
        self.in_proj = nn.Linear(d, 3 * d)
        self.out_proj = nn.Linear(d, d)
        self.linear1 = nn.Linear(d, config.dim_feedforward)
        self.linear2 = nn.Linear(config.dim_feedforward, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.activation = ACTIVATIONS[config.activation]()
        self.drop = nn.Dropout(config.dropout)

    def forward(self, x: Tensor) -> Tensor:
        """``(B, L, d_model) -> (B, L, d_model)``."""
        batch, length, d = x.shape
        qkv = self.in_proj(x).view(batch, length, 3, self.n_heads, d // self.n_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # each (B, heads, L, d_head)
        p = self.dropout if self.training else 0.0
        attn = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        x = self.norm1(x + self.drop(self.out_proj(attn.transpose(1, 2).reshape(batch, length, d))))
        ff = self.linear2(self.drop(self.activation(self.linear1(x))))
        return self.norm2(x + self.drop(ff))


class WorldModel(nn.Module):
    """The Episode Transformer ``g_phi(c, tau) -> (R_hat, e_hat_{1..T})``.

    Args:
        context_dim: ``d_c``.
        horizon: ``T``, desired-trajectory steps per episode (fixed: the positional embedding
            and the return head's aggregation over tokens have one entry per token).
        desired_dim: ``d_s = 2 * dof``.
        state_dim: ``d_e``, recorded environment state features per step.
        config: hyperparameters; ``None`` means ``WorldModelConfig()``.
    """

    def __init__(
        self,
        context_dim: int,
        horizon: int,
        desired_dim: int,
        state_dim: int,
        config: WorldModelConfig | None = None,
    ) -> None:
        super().__init__()
        for name, value in (
            ("context_dim", context_dim),
            ("horizon", horizon),
            ("desired_dim", desired_dim),
            ("state_dim", state_dim),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"WorldModel: {name} must be a positive int, got {value!r}")
        config = WorldModelConfig() if config is None else config
        self.config = config
        self.context_dim = context_dim
        self.horizon = horizon
        self.desired_dim = desired_dim
        self.state_dim = state_dim
        k, d = config.time_patch, config.d_model
        self.n_patches = math.ceil(horizon / k)
        self.n_tokens = 1 + self.n_patches

        self.context_norm = Normaliser((context_dim,))
        self.desired_norm = Normaliser((desired_dim,))
        self.return_norm = Normaliser(())
        self.context_proj = nn.Linear(context_dim, d)
        self.desired_proj = nn.Linear(k * desired_dim, d)
        self.pos_embedding = nn.Parameter(torch.randn(self.n_patches, d) * 0.02)
        self.input_norm = nn.LayerNorm(d)
        self.blocks = nn.ModuleList(EncoderBlock(config) for _ in range(config.n_blocks))
        self.return_token_head = mlp(d, (d,), 1, config.activation)
        self.return_over_tokens = nn.Linear(self.n_tokens, 1)
        if config.predict_states:
            self.state_norm = Normaliser((state_dim,))
            self.state_head = mlp(d, (d,), k * state_dim, config.activation)

    # -- input checks ---------------------------------------------------------------------

    def _check(
        self, name: str, x: Tensor, dims: tuple[int, ...], labels: str, batch: int | None = None
    ) -> int:
        """Raise unless ``x`` is a finite tensor of the model's dtype with shape ``(B, *dims)``.

        ``B`` must equal ``batch`` when given; returns ``B``.
        """
        expected = "(" + ", ".join(["B", *map(str, dims)]) + (",)" if not dims else ")")
        if not isinstance(x, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor of shape {expected}, got {type(x)}")
        if (
            x.dim() != 1 + len(dims)
            or tuple(x.shape[1:]) != dims
            or (batch is not None and x.shape[0] != batch)
        ):
            same_batch = "" if batch is None else f" with B = {batch}"
            raise ValueError(
                f"{name} must have shape {expected} = {labels}{same_batch}, got {tuple(x.shape)}"
            )
        dtype = self.pos_embedding.dtype
        if x.dtype != dtype:
            raise TypeError(f"{name} must have dtype {dtype} (the model's), got {x.dtype}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{name} contains NaN or inf")
        return x.shape[0]

    def _check_batch(
        self, context: Tensor, desired: Tensor, states: Tensor | None, returns: Tensor | None
    ) -> None:
        """Check the inputs and, unless ``None``, the targets of one batch."""
        batch = self._check(
            "desired", desired, (self.horizon, self.desired_dim), "(batch, horizon, desired_dim)"
        )
        self._check("context", context, (self.context_dim,), "(batch, context_dim)", batch)
        if returns is not None:
            self._check("returns", returns, (), "(batch,)", batch)
        if states is not None:
            self._check(
                "states",
                states,
                (self.horizon, self.state_dim),
                "(batch, horizon, state_dim)",
                batch,
            )

    # -- model ----------------------------------------------------------------------------

    @torch.no_grad()
    def fit_normalisers(
        self, context: Tensor, desired: Tensor, states: Tensor | None, returns: Tensor
    ) -> None:
        """Fit all normalisers from a dataset of ``N`` episodes (shapes as in :class:`ModelBatch`).

        ``states`` is required with a state head and ignored (may be ``None``) without one.
        Refitting changes what the trained network's outputs mean: fit once, e.g. on the seed
        episodes, or retrain afterwards.
        """
        if self.config.predict_states and states is None:
            raise ValueError("fit_normalisers: states are required when predict_states is True")
        self._check_batch(context, desired, states if self.config.predict_states else None, returns)
        self.context_norm.fit(context)
        self.desired_norm.fit(desired)
        self.return_norm.fit(returns)
        if self.config.predict_states:
            self.state_norm.fit(states)

    def _predict(self, context: Tensor, desired: Tensor, with_states: bool) -> WorldModelOutput:
        """Unchecked forward pass; see :meth:`forward`."""
        tokens = patch_time(self.desired_norm(desired), self.config.time_patch)
        x = self.input_norm(self.desired_proj(tokens) + self.pos_embedding)
        x = torch.cat([self.context_proj(self.context_norm(context)).unsqueeze(1), x], dim=1)
        for block in self.blocks:
            x = block(x)  # (B, 1 + P, d_model)
        per_token = self.return_token_head(x).squeeze(-1)  # (B, 1 + P)
        returns = self.return_over_tokens(per_token).squeeze(-1)
        if not with_states:
            return WorldModelOutput(returns, None)
        patched = self.state_head(x[:, 1:])  # (B, P, k * d_e)
        return WorldModelOutput(
            returns, unpatch_time(patched, self.config.time_patch, self.horizon)
        )

    def forward(self, context: Tensor, desired: Tensor) -> WorldModelOutput:
        """Predict from raw ``context`` ``(B, d_c)`` and ``desired`` ``(B, T, d_s)``.

        Returns normalised predictions: ``returns`` ``(B,)`` and ``states`` ``(B, T, d_e)``
        (``None`` without a state head).
        """
        self._check_batch(context, desired, None, None)
        return self._predict(context, desired, self.config.predict_states)

    def predict_return(self, context: Tensor, desired: Tensor, normalised: bool = False) -> Tensor:
        """``R_hat`` ``(B,)`` in return units (``normalised=True``: in the model's normalised
        units, as the policy update uses it); differentiable w.r.t. ``context`` and ``desired``.

        Skips the state head. For the policy update, ``self.requires_grad_(False)`` avoids
        computing the (unused) parameter gradients.
        """
        self._check_batch(context, desired, None, None)
        returns = self._predict(context, desired, False).returns
        return returns if normalised else self.return_norm.inverse(returns)

    def loss(self, batch: ModelBatch) -> ModelLoss:
        """Model loss of Eq. 4 in normalised units, smooth L1 with ``beta = 1``.

        Reduction: the return term is the mean over the batch; the state term is the mean over
        batch, time steps and state features (so it is on the return term's scale whatever
        ``T`` is; see ``WorldModelConfig.state_loss_weight``). ``batch.states`` is ignored
        without a state head.
        """
        with_states = self.config.predict_states
        if with_states and batch.states is None:
            raise ValueError("loss: batch.states is required when predict_states is True")
        states = batch.states if with_states else None
        self._check_batch(batch.context, batch.desired, states, batch.returns)
        out = self._predict(batch.context, batch.desired, with_states)
        return_loss = F.smooth_l1_loss(out.returns, self.return_norm(batch.returns))
        if not with_states:
            return ModelLoss(return_loss, return_loss, torch.zeros_like(return_loss))
        state_loss = F.smooth_l1_loss(out.states, self.state_norm(states))
        total = return_loss + self.config.state_loss_weight * state_loss
        return ModelLoss(total, return_loss, state_loss)


def fit_step(
    model: WorldModel, optimizer: torch.optim.Optimizer, batch: ModelBatch
) -> dict[str, Tensor | float]:
    """One model update: zero grads, :meth:`WorldModel.loss`, backward, optional clip, step.

    Zeroing first also discards any gradient a policy update left in the model's parameters.
    Returns ``loss``, ``return_loss``, ``state_loss`` and ``grad_norm`` (before clipping;
    the float NaN when ``config.max_grad_norm`` is ``None``, since then it is not computed) as
    detached 0-d tensors on the model's device: reading them is the caller's choice (a host
    sync per read on a GPU).
    """
    optimizer.zero_grad(set_to_none=True)
    losses = model.loss(batch)
    losses.total.backward()
    grad_norm: Tensor | float = math.nan
    if model.config.max_grad_norm is not None:
        grad_norm = nn.utils.clip_grad_norm_(model.parameters(), model.config.max_grad_norm)
    optimizer.step()
    return {
        "loss": losses.total.detach(),
        "return_loss": losses.returns.detach(),
        "state_loss": losses.states.detach(),
        "grad_norm": grad_norm,
    }


def time_forward_backward(
    model: WorldModel,
    batch_size: int = 64,
    repeats: int = 5,
    warmup: int = 2,
    input_grads_only: bool = False,
) -> list[float]:
    """Wall-clock seconds of each of ``repeats`` forward+backward passes on random inputs.

    ``input_grads_only=False`` times a model update (:meth:`WorldModel.loss` backpropagated to
    the parameters; their ``.grad`` is cleared afterwards). ``True`` times the policy update's
    pass through the model: :meth:`WorldModel.predict_return` differentiated w.r.t. ``context``
    and ``desired`` only, as with frozen model parameters. Uses the model's device, dtype and
    train/eval mode and the current ``torch.get_num_threads()``.
    """
    p = model.pos_embedding
    gen = torch.Generator().manual_seed(0)

    def rand(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=gen, dtype=p.dtype).to(p.device)

    batch = ModelBatch(
        rand(batch_size, model.context_dim).requires_grad_(input_grads_only),
        rand(batch_size, model.horizon, model.desired_dim).requires_grad_(input_grads_only),
        rand(batch_size, model.horizon, model.state_dim),
        rand(batch_size),
    )
    times = []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        if input_grads_only:
            predicted = model.predict_return(batch.context, batch.desired)
            torch.autograd.grad(predicted.sum(), [batch.context, batch.desired])
        else:
            model.zero_grad(set_to_none=True)
            model.loss(batch).total.backward()
        if p.device.type == "cuda":
            torch.cuda.synchronize(p.device)
        if i >= warmup:
            times.append(time.perf_counter() - start)
    model.zero_grad(set_to_none=True)
    return times
