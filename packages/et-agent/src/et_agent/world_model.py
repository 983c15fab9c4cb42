"""The Episode Transformer world model ``g_phi(c, tau) -> (R_hat, e_hat)`` (paper §3.1).

Shapes (``B`` batch, ``T`` the episode length in control steps, ``k`` time patch):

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

Return head ``"state-reward"`` (``WorldModelConfig.return_head``; not in the paper): the caller
gives the model the task's return as differentiable functions of the recorded states, named
terms ``state_return(c, tau, e) -> {name: (B,)}`` in return units (:data:`StateReturn`; for the
tasks of ``et_envs``, ``benchmarks.methods.state_returns`` builds them from the suite's reward
definitions: this package knows nothing of the tasks). ``f(c, tau, e)`` is the sum of the
terms but those named in ``WorldModelConfig.state_return_excluded``. The return head then
learns only the residual ``R - f(c, tau, e)`` of the recorded episodes (what ``f`` leaves out,
e.g. the action costs), and the predicted return is ``R_hat = f(c, tau, e_hat) +
residual_hat``: the policy's gradient reaches the trajectory through the predicted states,
where the learned head alone often has little. Excluding a term hands it to the residual: the
choice for a term that is a poor function of *predicted* states (a hinge on velocity peaks the
state head smooths away).

Units: the model works in normalised units. :class:`Normaliser` buffers, fitted once from data
with :meth:`WorldModel.fit_normalisers`, standardise ``c``, ``tau``, ``e`` and ``R`` per feature,
so losses are comparable across tasks. :meth:`WorldModel.forward` takes raw inputs and returns
normalised predictions; :meth:`WorldModel.predict_return` returns ``R_hat`` in return units and
is differentiable with respect to ``c`` and ``tau`` (the policy update backpropagates through it).
"""

from __future__ import annotations

import contextlib
import math
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from et_agent.modules import ACTIVATIONS, Activation, Normaliser, mlp

#: World-model architectures (``WorldModelConfig.architecture``).
Architecture = Literal["transformer", "mlp-weights", "mlp-trajectory"]
ARCHITECTURES: tuple[str, ...] = typing.get_args(Architecture)

#: What the return head predicts (``WorldModelConfig.return_head``; see the module docstring).
ReturnHead = Literal["learned", "state-reward"]
RETURN_HEADS: tuple[str, ...] = typing.get_args(ReturnHead)

#: ``state_return(context (B, d_c), desired (B, T, d_s), states (B, T, d_e)) -> {name: (B,)}``:
#: the parts of the episode return that are differentiable functions of the recorded states,
#: as named terms in return units (raw, unnormalised inputs).
StateReturn = Callable[[Tensor, Tensor, Tensor], dict[str, Tensor]]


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
        activation: ``"relu"``, ``"gelu"`` or ``"tanh"``, used in the blocks and in both heads.
        time_patch: ``k``, consecutive desired-trajectory steps per token (1 is the paper).
        predict_states: build the state head; ``False`` is the "return only" ablation.
        state_loss_weight: weight of the state term in :meth:`WorldModel.loss`. That term is a
            mean over time steps; ``state_loss_weight = T`` gives the literal sum over time of
            the paper's Eq. 4.
        max_grad_norm: clip the model gradient to this global L2 norm in :func:`fit_step`;
            ``None`` disables clipping.
        architecture: ``"transformer"`` (the paper's, over ``(c, tau)``), ``"mlp-trajectory"``
            (an MLP over ``c`` and the flattened ``tau``) or ``"mlp-weights"`` (an MLP over
            ``c`` and the MP weights ``w``); see :func:`build_world_model`. The MLPs predict
            the return only (no state head, ``predict_states`` is not used); they use
            ``mlp_hidden``, ``activation`` and ``dropout`` and none of the transformer fields.
        mlp_hidden: hidden widths of the MLP architectures.
        ensemble_size: ``K`` independently initialised models trained on the same batches;
            the policy is trained on their mean prediction (:class:`WorldModelEnsemble`).
        return_head: ``"learned"`` (the paper: the head predicts ``R``) or ``"state-reward"``
            (the head predicts the residual of a caller's :data:`StateReturn` on the predicted
            states; module docstring). ``"state-reward"`` needs the transformer with its
            state head.
        state_return_excluded: names of the :data:`StateReturn` terms left to the learned
            residual (only with ``"state-reward"``; each must be a term the function returns).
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
    architecture: Architecture = "transformer"
    mlp_hidden: tuple[int, ...] = (256, 256)
    ensemble_size: int = 1
    return_head: ReturnHead = "learned"
    state_return_excluded: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        excluded = self.state_return_excluded
        if isinstance(excluded, list):  # as a JSON config or an override writes it
            object.__setattr__(self, "state_return_excluded", excluded := tuple(excluded))
        if not isinstance(excluded, tuple) or not all(isinstance(n, str) for n in excluded):
            raise ValueError(
                "WorldModelConfig.state_return_excluded must be a tuple of term names, "
                f"got {excluded!r}"
            )
        if excluded and self.return_head != "state-reward":
            raise ValueError(
                "WorldModelConfig.state_return_excluded names terms of a state return: it needs "
                f'return_head="state-reward", got return_head={self.return_head!r}'
            )
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"WorldModelConfig.architecture must be one of {ARCHITECTURES}, "
                f"got {self.architecture!r}"
            )
        if self.return_head not in RETURN_HEADS:
            raise ValueError(
                f"WorldModelConfig.return_head must be one of {RETURN_HEADS}, "
                f"got {self.return_head!r}"
            )
        if self.return_head == "state-reward" and not (
            self.architecture == "transformer" and self.predict_states
        ):
            raise ValueError(
                'WorldModelConfig.return_head="state-reward" reads the predicted states: it '
                'needs architecture="transformer" and predict_states=True, got '
                f"architecture={self.architecture!r}, predict_states={self.predict_states!r}"
            )
        if any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.mlp_hidden):
            raise ValueError(
                f"WorldModelConfig.mlp_hidden must be positive ints, got {self.mlp_hidden!r}"
            )
        for name in (
            "ensemble_size",
            "d_model",
            "n_blocks",
            "n_heads",
            "dim_feedforward",
            "time_patch",
        ):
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
    batch, episode_length, dim = x.shape
    pad = -episode_length % k
    if pad:
        x = torch.cat([x, x[:, -1:].expand(batch, pad, dim)], dim=1)
    return x.reshape(batch, (episode_length + pad) // k, k * dim)


def unpatch_time(x: Tensor, k: int, episode_length: int) -> Tensor:
    """Inverse of :func:`patch_time`: ``(B, P, k * d) -> (B, episode_length, d)``, padding
    dropped."""
    batch, n_patches, width = x.shape
    return x.reshape(batch, n_patches * k, width // k)[:, :episode_length]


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
        episode_length: ``T``, desired-trajectory steps per episode (fixed: the positional embedding
            and the return head's aggregation over tokens have one entry per token).
        desired_dim: ``d_s = 2 * dof``.
        state_dim: ``d_e``, recorded environment state features per step.
        config: hyperparameters; ``None`` means ``WorldModelConfig()``.
        state_return: the task's return on the states, required with
            ``config.return_head == "state-reward"`` and refused otherwise.
    """

    def __init__(
        self,
        context_dim: int,
        episode_length: int,
        desired_dim: int,
        state_dim: int,
        config: WorldModelConfig | None = None,
        state_return: StateReturn | None = None,
    ) -> None:
        super().__init__()
        for name, value in (
            ("context_dim", context_dim),
            ("episode_length", episode_length),
            ("desired_dim", desired_dim),
            ("state_dim", state_dim),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"WorldModel: {name} must be a positive int, got {value!r}")
        config = WorldModelConfig() if config is None else config
        if (config.return_head == "state-reward") != (state_return is not None):
            raise ValueError(
                "WorldModel: a state_return function is needed exactly when "
                f'config.return_head == "state-reward" (return_head={config.return_head!r}, '
                f"state_return {'given' if state_return is not None else 'not given'})"
            )
        self.config = config
        self.state_return = state_return
        if state_return is not None:
            self._check_state_return_terms(context_dim, episode_length, desired_dim, state_dim)
        self.context_dim = context_dim
        self.episode_length = episode_length
        self.desired_dim = desired_dim
        self.state_dim = state_dim
        k, d = config.time_patch, config.d_model
        self.n_patches = math.ceil(episode_length / k)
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
        if state_return is not None:
            self.residual_norm = Normaliser(())

    # -- input checks ---------------------------------------------------------------------

    def _check(
        self, name: str, x: Tensor, dims: tuple[int, ...], labels: str, batch: int | None = None
    ) -> int:
        """:func:`_check_tensor` with the model's dtype; returns ``B``."""
        return _check_tensor(name, x, dims, labels, self.pos_embedding.dtype, batch)

    def _check_batch(
        self, context: Tensor, desired: Tensor, states: Tensor | None, returns: Tensor | None
    ) -> None:
        """Check the inputs and, unless ``None``, the targets of one batch."""
        batch = self._check(
            "desired",
            desired,
            (self.episode_length, self.desired_dim),
            "(batch, episode_length, desired_dim)",
        )
        self._check("context", context, (self.context_dim,), "(batch, context_dim)", batch)
        if returns is not None:
            self._check("returns", returns, (), "(batch,)", batch)
        if states is not None:
            self._check(
                "states",
                states,
                (self.episode_length, self.state_dim),
                "(batch, episode_length, state_dim)",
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
        if self.state_return is not None:
            self.residual_norm.fit(self._residual(context, desired, states, returns))

    def _check_state_return_terms(
        self, context_dim: int, episode_length: int, desired_dim: int, state_dim: int
    ) -> None:
        """Raise unless ``state_return`` returns named terms that include every excluded one."""
        with torch.no_grad():
            terms = self.state_return(
                torch.zeros(1, context_dim),
                torch.zeros(1, episode_length, desired_dim),
                torch.zeros(1, episode_length, state_dim),
            )
        if not isinstance(terms, dict) or not terms:
            raise ValueError(
                "WorldModel: state_return must return a dict of named (B,) terms, "
                f"got {type(terms).__name__}"
            )
        unknown = sorted(set(self.config.state_return_excluded) - set(terms))
        if unknown:
            raise ValueError(
                f"WorldModelConfig.state_return_excluded names {unknown}, which the state return "
                f"does not have; its terms: {sorted(terms)}"
            )

    def state_return_total(self, context: Tensor, desired: Tensor, states: Tensor) -> Tensor:
        """``f(c, tau, e)`` ``(B,)`` in return units, for raw ``states`` ``(B, T, d_e)`` (recorded
        or predicted): the state return's terms but the excluded ones ("state-reward" only)."""
        terms = self.state_return(context, desired, states)
        excluded = self.config.state_return_excluded
        return sum(value for name, value in terms.items() if name not in excluded)

    def _residual(
        self, context: Tensor, desired: Tensor, states: Tensor, returns: Tensor
    ) -> Tensor:
        """``R - f(c, tau, e)`` ``(B,)`` of recorded episodes, in return units."""
        return returns - self.state_return_total(context, desired, states)

    def _predict(self, context: Tensor, desired: Tensor, with_states: bool) -> WorldModelOutput:
        """Unchecked forward pass; see :meth:`forward`. With the ``"state-reward"`` head the
        returns are the normalised residual (:meth:`_full_return` turns them into ``R_hat``)."""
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
            returns, unpatch_time(patched, self.config.time_patch, self.episode_length)
        )

    def _full_return(self, context: Tensor, desired: Tensor, out: WorldModelOutput) -> Tensor:
        """``R_hat`` ``(B,)`` in return units from an output of :meth:`_predict` with the
        ``"state-reward"`` head: the state return on the predicted states plus the residual."""
        states = self.state_norm.inverse(out.states)
        return self.state_return_total(context, desired, states) + self.residual_norm.inverse(
            out.returns
        )

    def forward(self, context: Tensor, desired: Tensor) -> WorldModelOutput:
        """Predict from raw ``context`` ``(B, d_c)`` and ``desired`` ``(B, T, d_s)``.

        Returns normalised predictions: ``returns`` ``(B,)`` (``R_hat``, also with the
        ``"state-reward"`` head) and ``states`` ``(B, T, d_e)`` (``None`` without a state head).
        """
        self._check_batch(context, desired, None, None)
        out = self._predict(context, desired, self.config.predict_states)
        if self.state_return is None:
            return out
        return WorldModelOutput(
            self.return_norm(self._full_return(context, desired, out)), out.states
        )

    def predict_return(self, context: Tensor, desired: Tensor, normalised: bool = False) -> Tensor:
        """``R_hat`` ``(B,)`` in return units (``normalised=True``: in the model's normalised
        units, as the policy update uses it); differentiable w.r.t. ``context`` and ``desired``.

        Skips the state head unless the ``"state-reward"`` head reads it. For the policy
        update, ``self.requires_grad_(False)`` avoids computing the (unused) parameter
        gradients.
        """
        self._check_batch(context, desired, None, None)
        if self.state_return is None:  # the learned head's output is already normalised
            returns = self._predict(context, desired, False).returns
            return returns if normalised else self.return_norm.inverse(returns)
        returns = self._full_return(context, desired, self._predict(context, desired, True))
        return self.return_norm(returns) if normalised else returns

    def loss(self, batch: ModelBatch) -> ModelLoss:
        """Model loss of Eq. 4 in normalised units, smooth L1 with ``beta = 1``.

        Reduction: the return term is the mean over the batch; the state term is the mean over
        batch, time steps and state features (so it is on the return term's scale whatever
        ``T`` is; see ``WorldModelConfig.state_loss_weight``). ``batch.states`` is ignored
        without a state head. With the ``"state-reward"`` head the return term's target is
        the normalised residual ``R - f(c, tau, e)`` of the recorded states.
        """
        with_states = self.config.predict_states
        if with_states and batch.states is None:
            raise ValueError("loss: batch.states is required when predict_states is True")
        states = batch.states if with_states else None
        self._check_batch(batch.context, batch.desired, states, batch.returns)
        out = self._predict(batch.context, batch.desired, with_states)
        if self.state_return is None:
            target = self.return_norm(batch.returns)
        else:
            residual = self._residual(batch.context, batch.desired, states, batch.returns)
            target = self.residual_norm(residual)
        return_loss = F.smooth_l1_loss(out.returns, target)
        if not with_states:
            return ModelLoss(return_loss, return_loss, torch.zeros_like(return_loss))
        state_loss = F.smooth_l1_loss(out.states, self.state_norm(states))
        total = return_loss + self.config.state_loss_weight * state_loss
        return ModelLoss(total, return_loss, state_loss)


class MLPReturnModel(nn.Module):
    """An MLP ``g(c, x) -> R_hat`` over the context and a flattened input ``x`` (no state head).

    ``x`` is the desired trajectory ``tau`` ``(B, T, d_s)`` (architecture ``"mlp-trajectory"``)
    or the MP weights ``w`` ``(B, d_w)`` (``"mlp-weights"``); ``input_shape`` is its shape
    without ``B``, and its normaliser is per last-axis feature (pooled over time for ``tau``).
    Same interface as :class:`WorldModel` (``fit_normalisers``, ``forward``,
    ``predict_return``, ``loss``); ``forward`` returns ``states=None``, and states given to
    ``fit_normalisers`` / ``loss`` are ignored. Hidden layers: ``Linear, activation,
    Dropout(config.dropout)`` per width of ``config.mlp_hidden``.
    """

    def __init__(self, context_dim: int, input_shape: tuple[int, ...], config: WorldModelConfig):
        super().__init__()
        self.config = config
        self.context_dim = context_dim
        self.input_shape = tuple(input_shape)
        self.context_norm = Normaliser((context_dim,))
        self.desired_norm = Normaliser((self.input_shape[-1],))
        self.return_norm = Normaliser(())
        layers: list[nn.Module] = []
        width = context_dim + math.prod(self.input_shape)
        for size in config.mlp_hidden:
            layers += [
                nn.Linear(width, size),
                ACTIVATIONS[config.activation](),
                nn.Dropout(config.dropout),
            ]
            width = size
        self.net = nn.Sequential(*layers, nn.Linear(width, 1))

    def _check_inputs(self, context: Tensor, x: Tensor, returns: Tensor | None = None) -> None:
        dtype = self.net[-1].weight.dtype
        batch = _check_tensor("desired", x, self.input_shape, "the model's input", dtype)
        _check_tensor("context", context, (self.context_dim,), "(batch, context_dim)", dtype, batch)
        if returns is not None:
            _check_tensor("returns", returns, (), "(batch,)", dtype, batch)

    @torch.no_grad()
    def fit_normalisers(self, context: Tensor, desired: Tensor, states, returns: Tensor) -> None:
        """Fit the context, input and return normalisers (``states`` is ignored)."""
        self._check_inputs(context, desired, returns)
        self.context_norm.fit(context)
        self.desired_norm.fit(desired)
        self.return_norm.fit(returns)

    def _predict(self, context: Tensor, x: Tensor) -> Tensor:
        flat = self.desired_norm(x).reshape(x.shape[0], -1)
        return self.net(torch.cat([self.context_norm(context), flat], dim=1)).squeeze(-1)

    def forward(self, context: Tensor, desired: Tensor) -> WorldModelOutput:
        """Normalised ``returns`` ``(B,)``; ``states`` is ``None``."""
        self._check_inputs(context, desired)
        return WorldModelOutput(self._predict(context, desired), None)

    def predict_return(self, context: Tensor, desired: Tensor, normalised: bool = False) -> Tensor:
        """``R_hat`` ``(B,)`` in return units (or normalised); differentiable in the inputs."""
        returns = self.forward(context, desired).returns
        return returns if normalised else self.return_norm.inverse(returns)

    def loss(self, batch: ModelBatch) -> ModelLoss:
        """Smooth L1 of the normalised return (``batch.states`` ignored; state loss 0)."""
        self._check_inputs(batch.context, batch.desired, batch.returns)
        out = self._predict(batch.context, batch.desired)
        return_loss = F.smooth_l1_loss(out, self.return_norm(batch.returns))
        return ModelLoss(return_loss, return_loss, torch.zeros_like(return_loss))


class WorldModelEnsemble(nn.Module):
    """``K`` models of one architecture, initialised one after another (so they differ).

    Every member is fitted to the same normaliser data and trained on the same batches (the
    loss is the mean of the members' losses, so each member gets its own gradient);
    :meth:`predict_return` is the members' mean, :meth:`predict_members` all of them
    ``(K, B)`` (their spread is the disagreement the optional penalty uses).
    """

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)
        self.config = members[0].config

    @torch.no_grad()
    def fit_normalisers(self, context, desired, states, returns) -> None:
        for member in self.members:
            member.fit_normalisers(context, desired, states, returns)

    def predict_members(self, context: Tensor, desired: Tensor, normalised: bool = False) -> Tensor:
        """Each member's ``R_hat``: ``(K, B)``."""
        return torch.stack([m.predict_return(context, desired, normalised) for m in self.members])

    def predict_return(self, context: Tensor, desired: Tensor, normalised: bool = False) -> Tensor:
        """The members' mean ``R_hat`` ``(B,)``."""
        return self.predict_members(context, desired, normalised).mean(0)

    def forward(self, context: Tensor, desired: Tensor) -> WorldModelOutput:
        """The members' mean normalised return; ``states`` is the mean too (or ``None``)."""
        outs = [member(context, desired) for member in self.members]
        states = None if outs[0].states is None else torch.stack([o.states for o in outs]).mean(0)
        return WorldModelOutput(torch.stack([o.returns for o in outs]).mean(0), states)

    def loss(self, batch: ModelBatch) -> ModelLoss:
        losses = [member.loss(batch) for member in self.members]
        return ModelLoss(*(torch.stack(parts).mean() for parts in zip(*losses, strict=True)))


def build_world_model(
    context_dim: int,
    episode_length: int,
    desired_dim: int,
    weight_dim: int,
    state_dim: int,
    config: WorldModelConfig,
    state_return: StateReturn | None = None,
) -> nn.Module:
    """The world model ``config`` asks for: a :class:`WorldModel`, an :class:`MLPReturnModel`
    (input ``tau`` ``(B, T, desired_dim)`` or ``w`` ``(B, weight_dim)``), or for
    ``ensemble_size > 1`` a :class:`WorldModelEnsemble` of them. With ``ensemble_size = 1``
    the model itself is returned (not a one-member ensemble), so its parameters and state
    dict are those of a plain model. ``state_return``: see :class:`WorldModel`."""

    def member() -> nn.Module:
        if config.architecture == "transformer":
            return WorldModel(
                context_dim, episode_length, desired_dim, state_dim, config, state_return
            )
        if config.architecture == "mlp-trajectory":
            return MLPReturnModel(context_dim, (episode_length, desired_dim), config)
        return MLPReturnModel(context_dim, (weight_dim,), config)

    if config.ensemble_size == 1:
        return member()
    return WorldModelEnsemble([member() for _ in range(config.ensemble_size)])


@contextlib.contextmanager
def evaluating(model: nn.Module) -> Iterator[nn.Module]:
    """``model.eval()`` inside the block (dropout off), its previous mode restored after."""
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)


def _check_tensor(
    name: str,
    x: Tensor,
    dims: tuple[int, ...],
    labels: str,
    dtype: torch.dtype,
    batch: int | None = None,
) -> int:
    """Raise unless ``x`` is a finite ``dtype`` tensor of shape ``(B, *dims)`` (``B == batch``
    when given); returns ``B``."""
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
    if x.dtype != dtype:
        raise TypeError(f"{name} must have dtype {dtype} (the model's), got {x.dtype}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")
    return x.shape[0]


def fit_step(
    model: nn.Module, optimizer: torch.optim.Optimizer, batch: ModelBatch
) -> dict[str, Tensor | float]:
    """One update of a model of :func:`build_world_model`: zero grads, its ``loss``,
    backward, optional clip, step.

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
