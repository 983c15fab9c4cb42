"""Small network pieces shared by the policy, the world model and BB-TRPL.

``mlp`` builds every multilayer perceptron of the package; ``Normaliser`` is the one
per-feature standardisation, fitted once from data (the world model) or updated with running
statistics (BB-TRPL's value targets).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor, nn

Activation = Literal["relu", "gelu", "tanh"]
ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "tanh": nn.Tanh}


def mlp(
    d_in: int, hidden: Sequence[int], d_out: int | None, activation: str = "relu"
) -> nn.Sequential:
    """``Linear, act`` per hidden width, then a ``Linear`` to ``d_out``.

    ``d_out=None`` leaves out the output layer (a trunk ending in the activation).
    Layers are created in order, so the parameter initialisation consumes torch's global
    generator in that order.
    """
    if activation not in ACTIVATIONS:
        raise ValueError(
            f"mlp: activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}"
        )
    layers: list[nn.Module] = []
    width = d_in
    for size in hidden:
        layers += [nn.Linear(width, size), ACTIVATIONS[activation]()]
        width = size
    if d_out is not None:
        layers.append(nn.Linear(width, d_out))
    return nn.Sequential(*layers)


class Normaliser(nn.Module):
    """Per-feature standardisation ``y = (x - mean) / std``, statistics kept as buffers.

    Until fitted it is the identity (mean 0, std 1). :meth:`fit` sets the statistics from one
    dataset; with ``running=True``, :meth:`update` instead merges each batch into running
    statistics (count, mean, sum of squared deviations; Chan et al.'s parallel update) over
    everything seen. Either way the std is the population std, and a feature whose std is at
    most ``eps`` (constant in the data, or fewer than two samples) gets std 1: it is only
    shifted.

    Args:
        shape: feature shape; ``()`` for a scalar such as the return.
        eps: std threshold, in the data's units.
        dtype: dtype of the statistics (normalised outputs are cast back to the input's).
        running: keep running statistics for :meth:`update` (buffers ``count`` and ``m2``).
    """

    def __init__(
        self,
        shape: tuple[int, ...] = (),
        eps: float = 1e-6,
        dtype: torch.dtype = torch.float32,
        running: bool = False,
    ) -> None:
        super().__init__()
        self.shape = tuple(shape)
        self.eps = eps
        self.running = running
        self.register_buffer("mean", torch.zeros(self.shape, dtype=dtype))
        self.register_buffer("std", torch.ones(self.shape, dtype=dtype))
        if running:
            self.register_buffer("count", torch.zeros((), dtype=dtype))
            self.register_buffer("m2", torch.zeros(self.shape, dtype=dtype))

    def _flat(self, data: Tensor, what: str) -> Tensor:
        n = len(self.shape)
        if data.dim() < n or tuple(data.shape[data.dim() - n :]) != self.shape:
            raise ValueError(
                f"Normaliser: {what} must have shape (..., {', '.join(map(str, self.shape))}), "
                f"got {tuple(data.shape)}"
            )
        flat = data.reshape(-1, *self.shape).to(self.mean.dtype)
        if flat.shape[0] == 0 or data.dim() == n:
            raise ValueError(
                f"Normaliser: {what} needs at least one sample, got {tuple(data.shape)}"
            )
        if not torch.isfinite(flat).all():
            raise ValueError(f"Normaliser: {what} contains NaN or inf")
        return flat

    def _set_std(self, std: Tensor) -> None:
        self.std.copy_(torch.where(std > self.eps, std, torch.ones_like(std)))

    @torch.no_grad()
    def fit(self, data: Tensor) -> Normaliser:
        """Set mean and std from ``data`` ``(N, ..., *shape)``, pooling all leading dims."""
        flat = self._flat(data, "data")
        self.mean.copy_(flat.mean(0))
        self._set_std(flat.std(0, correction=0))
        return self

    @torch.no_grad()
    def update(self, batch: Tensor) -> Normaliser:
        """Merge ``batch`` ``(N, ..., *shape)`` into the running statistics (``running=True``)."""
        if not self.running:
            raise RuntimeError("Normaliser.update needs running=True")
        x = self._flat(batch, "batch")
        n = x.shape[0]
        batch_mean = x.mean(0)
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean.add_(delta * n / total)
        self.m2.add_((x - batch_mean).square().sum(0) + delta * delta * self.count * n / total)
        self.count.copy_(total)
        self._set_std(torch.sqrt(self.m2 / self.count))
        return self

    def forward(self, x: Tensor) -> Tensor:
        """Normalise ``x`` of shape ``(..., *shape)``."""
        return ((x.to(self.mean.dtype) - self.mean) / self.std).to(x.dtype)

    def inverse(self, y: Tensor) -> Tensor:
        """Map normalised ``y`` of shape ``(..., *shape)`` back to data units."""
        return (y.to(self.mean.dtype) * self.std + self.mean).to(y.dtype)
