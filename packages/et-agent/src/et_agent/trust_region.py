"""Differentiable trust-region projections of Gaussian policies (Otto et al., 2021).

``project(p, old, config)`` returns the Gaussian closest to ``p`` whose mean part and covariance
part of the distance to ``old`` are at most ``mean_bound`` and ``cov_bound``; a batch element
already inside both bounds is returned unchanged (exactly). Mean and covariance are projected
independently, each in closed form or by a 1-D root search, and every projection is
differentiable w.r.t. both ``p`` and ``old``. Internals run in float64; the result has ``p``'s
dtype. Distances (``d`` the dimension, ``M = (mu - mu_o)^T Sigma_o^{-1} (mu - mu_o)``):

- ``"kl"``: mean part ``M / 2``; covariance part
  ``(tr(Sigma_o^{-1} Sigma) - d + ln det Sigma_o - ln det Sigma) / 2``, i.e.
  ``KL(p || old)`` split in two. The covariance projection solves
  ``min KL(S || Sigma) s.t. KL(S || Sigma_o) <= eps``; its solution is
  ``S^{-1} = (Sigma^{-1} + eta Sigma_o^{-1}) / (1 + eta)`` with the multiplier ``eta > 0`` found
  by a safeguarded Newton search on the scalar constraint in ``ln eta`` (no grad through the
  iterations); the gradient of ``eta`` comes from the implicit function theorem.
- ``"w2"``: the scale-invariant 2-Wasserstein distance, mean part ``M``, covariance part
  ``tr((I - C)^2)``, ``C = Sigma_o^{-1/2} Sigma^{1/2}`` (symmetric square roots; exact W2 when the
  covariances commute). Projection: ``Sigma^{1/2}`` interpolated towards ``Sigma_o^{1/2}``.
- ``"frobenius"``: mean part ``M``, covariance part ``||Sigma - Sigma_o||_F^2``. Projection:
  ``Sigma`` interpolated towards ``Sigma_o``.

For the means (all three): ``mu~ = mu_o + sqrt(eps_mu / m) (mu - mu_o)`` when the mean part
``m > eps_mu``, which lies exactly on the bound. For ``w2``/``frobenius`` the interpolation
``X~ = (X + eta X_o) / (1 + eta)``, ``eta = sqrt(part / eps) - 1``, divides the covariance part
by ``(1 + eta)^2`` and so lands exactly on the bound too.

``trust_region_loss`` is ``beta * d(p || stop_grad(projected))`` in the projection's distance.
The ``old`` policy of the Episode Transformer is ``et_agent.policy.EMAPolicy``.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Literal

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from et_agent.gaussian import Gaussian

Projection = Literal["kl", "w2", "frobenius"]
PROJECTIONS: tuple[str, ...] = typing.get_args(Projection)

_F64 = torch.float64
_LOG_ETA_MIN = math.log(1e-16)  # lower end of the multiplier search, ln(eta)
_NEWTON_MAX_ITER = 100  # bisection alone shrinks any bracket used here to 1e-12 in < 60
_NEWTON_TOL = 1e-12  # in ln(eta)


@dataclass(frozen=True)
class TrustRegionConfig:
    """Trust-region layer settings (defaults: paper Table 1, 5D reacher).

    Attributes:
        projection: one of ``PROJECTIONS``.
        mean_bound: ``eps_mu``, bound on the mean part of the distance to the old policy.
        cov_bound: ``eps_Sigma``, bound on the covariance part.
        loss_weight: ``beta``, weight of the trust-region loss.
    """

    projection: Projection = "kl"
    mean_bound: float = 0.05
    cov_bound: float = 5e-4
    loss_weight: float = 10.0

    def __post_init__(self) -> None:
        if self.projection not in PROJECTIONS:
            raise ValueError(
                f"TrustRegionConfig: projection must be one of {PROJECTIONS}, "
                f"got {self.projection!r}"
            )
        for name in ("mean_bound", "cov_bound"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TrustRegionConfig: {name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.loss_weight) and self.loss_weight >= 0):
            raise ValueError(
                f"TrustRegionConfig: loss_weight must be finite and >= 0, got {self.loss_weight}"
            )


@dataclass(frozen=True)
class TrustRegionLoss:
    """``total = mean + cov``; each is ``beta`` times the batch average of that distance part."""

    total: Tensor
    mean: Tensor
    cov: Tensor


@dataclass(frozen=True)
class ProjectionStats:
    """Projection activity over a batch, 0-d tensors without grad.

    ``*_projected``: fraction of batch elements whose mean / covariance part exceeded its bound.
    ``*_before`` / ``*_after``: batch mean of that distance part to the old policy, for the
    unprojected and the projected policy.
    """

    mean_projected: Tensor
    cov_projected: Tensor
    mean_before: Tensor
    mean_after: Tensor
    cov_before: Tensor
    cov_after: Tensor

    def as_dict(self, prefix: str = "") -> dict[str, Tensor]:
        """The 0-d tensors for logging (``et_agent.loop.StatsLog`` reads them once per row),
        keys ``prefix + field name``."""
        return {prefix + f.name: getattr(self, f.name) for f in fields(self)}


def distance_parts(p: Gaussian, q: Gaussian, projection: str) -> tuple[Tensor, Tensor]:
    """Mean and covariance parts of the distance ``d(p || q)``, each of shape ``(B,)``.

    ``projection`` picks the distance (module docstring); ``q`` supplies ``Sigma_o``.
    """
    _check_projection(projection)
    _check_pair(p, q, ("p", "q"))
    mean_part, cov_part = _parts(p.to(_F64), q.to(_F64), projection)
    return mean_part.to(p.mean.dtype), cov_part.to(p.mean.dtype)


def project(p: Gaussian, old: Gaussian, config: TrustRegionConfig) -> Gaussian:
    """Project each of the ``B`` Gaussians ``p`` onto the trust region around ``old``.

    Args:
        p: the policy's distribution, mean ``(B, d)``, scale_tril ``(B, d)`` or ``(B, d, d)``.
        old: the old policy's distribution, same shapes as ``p``.
        config: projection type and bounds.

    Returns:
        The projected Gaussian (same shapes and dtype as ``p``), differentiable w.r.t. ``p`` and
        ``old``.
    """
    _check_pair(p, old, ("policy", "old policy"))
    p64, old64 = p.to(_F64), old.to(_F64)
    mean_part = _mean_part(p64.mean, old64, config.projection)
    mean = _project_mean(p64.mean, old64.mean, mean_part, config.mean_bound)
    scale = _project_cov(p64.scale_tril, old64.scale_tril, config.cov_bound, config.projection)
    return Gaussian(mean, scale).to(p.mean.dtype)


def trust_region_loss(
    p: Gaussian, projected: Gaussian, config: TrustRegionConfig
) -> TrustRegionLoss:
    """``beta * d(p || stop_grad(projected))`` split into mean and covariance parts.

    Pulls the unprojected policy towards its projection, so it does not drift away from the
    trust region (Otto et al., 2021). Scalars, differentiable w.r.t. ``p``.
    """
    mean_part, cov_part = distance_parts(p, projected.detach(), config.projection)
    mean = config.loss_weight * mean_part.mean()
    cov = config.loss_weight * cov_part.mean()
    return TrustRegionLoss(mean + cov, mean, cov)


@torch.no_grad()
def projection_stats(
    p: Gaussian, projected: Gaussian, old: Gaussian, config: TrustRegionConfig
) -> ProjectionStats:
    """How active the projection ``projected = project(p, old, config)`` was on this batch."""
    _check_pair(p, old, ("policy", "old policy"))
    _check_pair(projected, old, ("projected policy", "old policy"))
    old64 = old.to(_F64)
    mean_before, cov_before = _parts(p.to(_F64), old64, config.projection)
    mean_after, cov_after = _parts(projected.to(_F64), old64, config.projection)
    return ProjectionStats(
        mean_projected=(mean_before > config.mean_bound).double().mean(),
        cov_projected=(cov_before > config.cov_bound).double().mean(),
        mean_before=mean_before.mean(),
        mean_after=mean_after.mean(),
        cov_before=cov_before.mean(),
        cov_after=cov_after.mean(),
    )


# ---------------------------------------------------------------------------------------------
# distances (float64 internals)


def _parts(p: Gaussian, q: Gaussian, projection: str) -> tuple[Tensor, Tensor]:
    return (
        _mean_part(p.mean, q, projection),
        _cov_part(p.scale_tril, q.scale_tril, projection),
    )


def _mean_part(mean: Tensor, old: Gaussian, projection: str) -> Tensor:
    """``M / 2`` for KL, ``M`` otherwise, ``M`` the Mahalanobis distance under ``old``."""
    maha = old.whiten(mean).square().sum(-1)
    return 0.5 * maha if projection == "kl" else maha


def _cov_part(scale: Tensor, old_scale: Tensor, projection: str) -> Tensor:
    if projection == "kl":
        return _kl_cov_part(scale, old_scale)
    if projection == "w2":
        return _w2_cov_part(_sqrt_cov(scale), _sqrt_cov(old_scale))
    return _frobenius_cov_part(_cov(scale), _cov(old_scale))


def _kl_cov_part(scale: Tensor, old_scale: Tensor) -> Tensor:
    """``(tr(Sigma_o^-1 Sigma) - d + ln det Sigma_o - ln det Sigma) / 2`` from the factors."""
    if scale.dim() == 2:
        delta = (scale / old_scale).square() - 1.0
        return 0.5 * (delta - torch.log1p(delta)).sum(-1)
    k = torch.linalg.solve_triangular(old_scale, scale, upper=False)  # L_o^-1 L, lower
    d = scale.shape[-1]
    return 0.5 * (k.square().sum((-2, -1)) - d) - k.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def _w2_cov_part(sqrt: Tensor, old_sqrt: Tensor) -> Tensor:
    """``tr((I - C)^2)``, ``C = old_sqrt^-1 sqrt``, from symmetric square roots (or stds)."""
    if sqrt.dim() == 2:
        return (1.0 - sqrt / old_sqrt).square().sum(-1)
    c = torch.linalg.solve(old_sqrt, sqrt)
    d = sqrt.shape[-1]
    return d + (c * c.mT).sum((-2, -1)) - 2.0 * c.diagonal(dim1=-2, dim2=-1).sum(-1)


def _frobenius_cov_part(cov: Tensor, old_cov: Tensor) -> Tensor:
    """``||Sigma - Sigma_o||_F^2`` from covariances ``(B, d, d)`` or variances ``(B, d)``."""
    return (cov - old_cov).square().flatten(1).sum(-1)


def _cov(scale: Tensor) -> Tensor:
    """Variances ``(B, d)`` for a diagonal, covariances ``(B, d, d)`` for a full scale."""
    return scale.square() if scale.dim() == 2 else scale @ scale.mT


def _sqrt_cov(scale: Tensor) -> Tensor:
    """Standard deviations for a diagonal, the symmetric ``Sigma^{1/2}`` for a full scale."""
    return scale if scale.dim() == 2 else _SymmetricSqrt.apply(scale @ scale.mT)


class _SymmetricSqrt(torch.autograd.Function):
    """Principal square root of symmetric PD matrices ``(B, d, d)``.

    Backward solves the Sylvester equation ``S dS + dS S = dA`` in the eigenbasis,
    ``dS_ij = dA_ij / (s_i + s_j)``: finite even for repeated eigenvalues, where differentiating
    ``eigh`` itself is not.
    """

    @staticmethod
    def forward(ctx, a: Tensor) -> Tensor:
        evals, evecs = torch.linalg.eigh(a)
        roots = evals.clamp_min(0.0).sqrt()
        ctx.save_for_backward(evecs, roots)
        return (evecs * roots.unsqueeze(-2)) @ evecs.mT

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor) -> Tensor:
        evecs, roots = ctx.saved_tensors
        g = evecs.mT @ (0.5 * (grad + grad.mT)) @ evecs
        g = g / (roots.unsqueeze(-1) + roots.unsqueeze(-2))
        return evecs @ g @ evecs.mT


# ---------------------------------------------------------------------------------------------
# projections (float64 internals)


def _project_mean(mean: Tensor, old_mean: Tensor, part: Tensor, bound: float) -> Tensor:
    """Shrink ``mean - old_mean`` by ``sqrt(bound / part)`` where ``part > bound``."""
    factor = (bound / part.clamp_min(bound)).sqrt().unsqueeze(-1)
    projected = old_mean + factor * (mean - old_mean)
    return torch.where((part > bound).unsqueeze(-1), projected, mean)


def _project_cov(scale: Tensor, old_scale: Tensor, bound: float, projection: str) -> Tensor:
    """Projected scale: rows inside the bound are copied, the others projected."""
    if projection == "kl":
        with torch.no_grad():  # only decides which rows to project
            part = _kl_cov_part(scale, old_scale)
        return _replace_rows(
            part > bound, scale, lambda rows: _kl_project(scale[rows], old_scale[rows], bound)
        )
    diag = scale.dim() == 2
    if projection == "w2":  # interpolate square roots
        x, old_x = _sqrt_cov(scale), _sqrt_cov(old_scale)
        part = _w2_cov_part(x, old_x)
        to_scale = _identity if diag else _cholesky_of_square
    else:  # frobenius: interpolate covariances
        x, old_x = _cov(scale), _cov(old_scale)
        part = _frobenius_cov_part(x, old_x)
        to_scale = torch.sqrt if diag else torch.linalg.cholesky

    def interpolate(rows: Tensor) -> Tensor:
        eta = (part[rows] / bound).sqrt() - 1.0
        eta = eta.view(-1, *([1] * (x.dim() - 1)))
        return to_scale((x[rows] + eta * old_x[rows]) / (1.0 + eta))

    return _replace_rows(part > bound, scale, interpolate)


def _replace_rows(mask: Tensor, x: Tensor, compute: Callable[[Tensor], Tensor]) -> Tensor:
    """``x`` with the rows where ``mask`` holds replaced by ``compute(row indices)``."""
    rows = mask.nonzero().squeeze(-1)
    if rows.numel() == 0:
        return x
    return x.index_copy(0, rows, compute(rows))


def _identity(x: Tensor) -> Tensor:
    return x


def _cholesky_of_square(sqrt: Tensor) -> Tensor:
    return torch.linalg.cholesky(sqrt @ sqrt.mT)


def _kl_project(scale: Tensor, old_scale: Tensor, bound: float) -> Tensor:
    """KL covariance projection of rows whose covariance part exceeds ``bound``.

    Whitened by the old covariance (``x -> L_o^-1 x``), ``p``'s precision is
    ``P = L_o^T Sigma^-1 L_o`` and the projected covariance is ``C = (1 + eta)(P + eta I)^-1``
    (``_KLWhitenedProjection``); back in the original coordinates it is ``L_o C L_o^T``, with
    Cholesky factor ``L_o chol(C)``.
    """
    if scale.dim() == 2:  # P and C are diagonal: their diagonals
        precision = (old_scale / scale).square()
        return old_scale * _KLWhitenedProjection.apply(precision, bound).sqrt()
    k_inv = torch.linalg.solve_triangular(scale, old_scale, upper=False)  # L^-1 L_o
    whitened = _KLWhitenedProjection.apply(k_inv.mT @ k_inv, bound)
    return old_scale @ torch.linalg.cholesky(whitened)


class _KLWhitenedProjection(torch.autograd.Function):
    """Whitened precision ``P`` ``(B, d, d)`` (or its diagonal ``(B, d)``) ``->`` projected
    whitened covariance ``C = (1 + eta)(P + eta I)^-1`` with ``eta`` such that the KL
    covariance part of ``C`` against ``I``, ``f = (tr C - d - ln det C) / 2``, equals ``bound``.

    Exact gradient: ``dC = (-C dP C + (C - C^2) d eta) / (1 + eta)`` with, by the implicit
    function theorem on ``f(eta, P) = bound``, ``d eta = <C - C^2, dP> / ||C - I||_F^2``
    (from ``df/dP = (C - C^2) / (2(1 + eta))`` and ``df/d eta = -||C - I||_F^2 / (2(1 + eta))``).
    """

    @staticmethod
    def forward(ctx, precision: Tensor, bound: float) -> Tensor:
        diag = precision.dim() == 2
        rho = precision if diag else torch.linalg.eigvalsh(precision)
        eta = _solve_kl_multiplier(rho, bound)
        if diag:
            whitened = (1.0 + eta.unsqueeze(-1)) / (precision + eta.unsqueeze(-1))
        else:
            eye = torch.eye(precision.shape[-1], dtype=precision.dtype, device=precision.device)
            shifted = precision + eta.view(-1, 1, 1) * eye
            whitened = (1.0 + eta.view(-1, 1, 1)) * torch.cholesky_inverse(
                torch.linalg.cholesky(shifted)
            )
        ctx.save_for_backward(whitened, eta)
        return whitened

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None]:
        cov, eta = ctx.saved_tensors
        if cov.dim() == 2:
            cgc, cov_sq, eye = cov * grad * cov, cov * cov, 1.0
        else:
            grad = 0.5 * (grad + grad.mT)
            cov_sq = cov @ cov
            cgc = cov @ grad @ cov
            eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
        d_cov_d_eta = cov - cov_sq  # times 1 / (1 + eta)
        inner = (grad * d_cov_d_eta).flatten(1).sum(-1)
        norm = (cov - eye).square().flatten(1).sum(-1)
        weight = (inner / norm).view(-1, *([1] * (cov.dim() - 1)))
        scale = (1.0 + eta).view_as(weight)
        return (weight * d_cov_d_eta - cgc) / scale, None


def _solve_kl_multiplier(rho: Tensor, bound: float) -> Tensor:
    """``eta > 0`` with ``f(eta) = bound``, shape ``(B,)``, for eigenvalues ``rho`` ``(B, d)``.

    ``f(eta) = sum(delta - ln(1 + delta)) / 2``, ``delta_i = (1 - rho_i) / (rho_i + eta)``, is
    the KL covariance part of ``(1 + eta)(P + eta I)^-1`` (eigenvalues ``1 + delta_i``); it
    decreases strictly from ``f(0)`` (above ``bound`` for every row given) to 0. Newton on
    ``h(x) = ln f(e^x) - ln bound`` (close to linear in ``x`` for large ``eta``) inside a bracket
    ``[lo, hi]`` that it keeps, with bisection whenever a step would leave the bracket;
    vectorised over the batch.
    """
    log_bound = math.log(bound)

    def residual(x: Tensor) -> tuple[Tensor, Tensor]:
        eta = x.exp().unsqueeze(-1)
        delta = (1.0 - rho) / (rho + eta)
        part = 0.5 * (delta - torch.log1p(delta)).sum(-1)
        slope = -0.5 * (delta.square() / ((1.0 + delta) * (rho + eta))).sum(-1)  # df/d eta
        return part.log() - log_bound, eta.squeeze(-1) * slope / part

    lo = torch.full(rho.shape[:1], _LOG_ETA_MIN, dtype=rho.dtype, device=rho.device)
    # Where the second-order expansion of f puts it at about bound / 4:
    hi = ((1.0 - rho).square().sum(-1) / bound).sqrt().log1p()
    for _ in range(60):  # widen until h(hi) < 0 everywhere (rarely more than once)
        h_hi, _ = residual(hi)
        if not (h_hi >= 0).any():
            break
        hi = torch.where(h_hi >= 0, hi + math.log(10.0), hi)
    x = hi
    for _ in range(_NEWTON_MAX_ITER):
        h, dh = residual(x)
        lo = torch.where(h > 0, x, lo)
        hi = torch.where(h < 0, x, hi)
        step = h / dh
        newton = x - step
        inside = (newton >= lo) & (newton <= hi)
        x = torch.where(inside, newton, 0.5 * (lo + hi))
        if ((inside & (step.abs() < _NEWTON_TOL)) | (hi - lo < _NEWTON_TOL)).all():
            break
    return x.exp()


# ---------------------------------------------------------------------------------------------
# input checks


def _check_projection(projection: str) -> None:
    if projection not in PROJECTIONS:
        raise ValueError(f"projection must be one of {PROJECTIONS}, got {projection!r}")


def _check_pair(p: Gaussian, q: Gaussian, names: tuple[str, str]) -> None:
    p.validate(names[0])
    q.validate(names[1])
    if p.mean.shape != q.mean.shape or p.scale_tril.shape != q.scale_tril.shape:
        raise ValueError(
            f"{names[0]} and {names[1]} must have the same shapes (and covariance type): "
            f"mean {tuple(p.mean.shape)} vs {tuple(q.mean.shape)}, "
            f"scale_tril {tuple(p.scale_tril.shape)} vs {tuple(q.scale_tril.shape)}"
        )
