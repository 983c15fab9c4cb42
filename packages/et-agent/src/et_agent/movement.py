"""Differentiable trajectory generators on the basis matrices of ``et_envs.movement``.

``TorchProMP`` is built from an ``et_envs.movement.ProMP``, ``TorchProDMP`` from an
``et_envs.movement.ProDMP``; :func:`torch_primitive` picks the one for an episodic env's ``mp``.
Both are called as ``module(w, q0, qd0)`` (a ProMP ignores ``qd0``, as the NumPy one does).
The basis is computed once, by et_envs (NumPy); this module only turns it into torch buffers,
so the agent unrolls exactly the trajectories the episodic env executes.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from et_envs.movement import DMP, ProDMP, ProMP
from et_envs.movement.prodmp import boundary_coefficients


class TorchProMP(nn.Module):
    """Batched, differentiable ``(w, q0) -> (q_des, qd_des)`` for one ``ProMP``.

    Buffers ``basis_pos`` and ``basis_vel`` of shape ``(T, n_basis)`` are copies of the NumPy
    generator's (``weight_scale`` folded in); they follow ``.to(dtype/device)``.

    Args:
        promp: the et_envs generator whose basis to use.
        dtype: dtype of the buffers; ``None`` means ``torch.get_default_dtype()``.
    """

    basis_pos: Tensor
    basis_vel: Tensor

    def __init__(self, promp: ProMP, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if not isinstance(promp, ProMP):
            raise TypeError(f"TorchProMP: expected an et_envs.movement.ProMP, got {type(promp)}")
        dtype = torch.get_default_dtype() if dtype is None else dtype
        self.dof = int(promp.dof)
        self.n_basis = int(promp.n_basis)
        self.T = int(promp.T)
        self.dt = float(promp.dt)
        # np arrays are read-only: copy before wrapping.
        self.register_buffer("basis_pos", torch.tensor(promp.basis_pos.copy(), dtype=dtype))
        self.register_buffer("basis_vel", torch.tensor(promp.basis_vel.copy(), dtype=dtype))

    @property
    def num_weights(self) -> int:
        """Length of the flat weight vector, ``dof * n_basis``."""
        return self.dof * self.n_basis

    def forward(self, w: Tensor, q0: Tensor, qd0: Tensor | None = None) -> Tensor:
        """Desired trajectory for joint-major flat weights.

        Args:
            w: shape ``(B, dof * n_basis)``; ``w[:, j * n_basis + i]`` weights basis ``i`` of joint
                ``j`` (radians or metres).
            q0: shape ``(B, dof)``, the controlled joints' positions at reset.
            qd0: ignored (one signature for every primitive; a ProMP's start velocity is that
                of its basis).

        Returns:
            shape ``(B, T, 2 * dof)``: ``q_des`` in ``[..., :dof]``, ``qd_des`` (per second) in
            ``[..., dof:]``, at the sample times ``t_k = k * dt``, ``k = 1..T``.
        """
        if w.dim() != 2 or w.shape[1] != self.num_weights:
            raise ValueError(
                f"TorchProMP: w must have shape (B, {self.num_weights}) = (B, dof {self.dof} x "
                f"n_basis {self.n_basis}), got {tuple(w.shape)}"
            )
        if q0.shape != (w.shape[0], self.dof):
            raise ValueError(
                f"TorchProMP: q0 must have shape (B, dof) = ({w.shape[0]}, {self.dof}), "
                f"got {tuple(q0.shape)}"
            )
        if w.dtype != self.basis_pos.dtype or q0.dtype != self.basis_pos.dtype:
            raise ValueError(
                f"TorchProMP: w ({w.dtype}) and q0 ({q0.dtype}) must have the module's dtype "
                f"{self.basis_pos.dtype}; cast them or call .to(dtype) on the module"
            )
        weights = w.reshape(-1, self.dof, self.n_basis).mT  # (B, n_basis, dof)
        q_des = q0.unsqueeze(1) + self.basis_pos @ weights
        qd_des = self.basis_vel @ weights
        return torch.cat((q_des, qd_des), dim=-1)


class TorchProDMP(nn.Module):
    """Batched, differentiable ``(w, q0, qd0) -> (q_des, qd_des)`` for one ``ProDMP``.

    The episode's plan: it starts at ``t_0 = 0`` in ``(q0, qd0)`` and covers ``t_k = k * dt``,
    ``k = 1..T``, as the episodic env with ``mp="prodmp"`` executes it. Buffers (copies of the
    NumPy generator's arrays, scales folded in, rows ``k = 0..T``; they follow
    ``.to(dtype/device)``): ``basis_pos`` / ``basis_vel`` ``(T + 1, weights_per_dof)`` and
    ``homogeneous_pos`` / ``homogeneous_vel`` ``(T + 1, 2)``. The boundary conditions are solved
    by ``et_envs.movement.prodmp.boundary_coefficients``, the NumPy generator's own function.

    Args:
        prodmp: the et_envs generator whose basis to use.
        dtype: dtype of the buffers; ``None`` means ``torch.get_default_dtype()``.
    """

    basis_pos: Tensor
    basis_vel: Tensor
    homogeneous_pos: Tensor
    homogeneous_vel: Tensor

    def __init__(self, prodmp: ProDMP, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if not isinstance(prodmp, ProDMP):
            raise TypeError(f"TorchProDMP: expected an et_envs.movement.ProDMP, got {type(prodmp)}")
        dtype = torch.get_default_dtype() if dtype is None else dtype
        self.dof = int(prodmp.dof)
        self.weights_per_dof = int(prodmp.weights_per_dof)
        self.T = int(prodmp.T)
        self.dt = float(prodmp.dt)
        for name in ("basis_pos", "basis_vel", "homogeneous_pos", "homogeneous_vel"):
            # np arrays are read-only: copy before wrapping.
            self.register_buffer(name, torch.tensor(getattr(prodmp, name).copy(), dtype=dtype))

    @property
    def num_weights(self) -> int:
        """Length of the flat weight vector, ``dof * weights_per_dof``."""
        return self.dof * self.weights_per_dof

    def forward(self, w: Tensor, q0: Tensor, qd0: Tensor) -> Tensor:
        """Desired trajectory of the episode's plan.

        Args:
            w: shape ``(B, dof * weights_per_dof)``; per joint its forcing weights, then its goal
                unless the ProDMP disables goals (layout: ``et_envs.movement.prodmp``).
            q0: shape ``(B, dof)``, the controlled joints' positions at reset.
            qd0: shape ``(B, dof)``, their velocities at reset (per second).

        Returns:
            shape ``(B, T, 2 * dof)``: ``q_des`` in ``[..., :dof]``, ``qd_des`` (per second) in
            ``[..., dof:]``, at ``t_k = k * dt``, ``k = 1..T``.
        """
        if w.dim() != 2 or w.shape[1] != self.num_weights:
            raise ValueError(
                f"TorchProDMP: w must have shape (B, {self.num_weights}) = (B, dof {self.dof} x "
                f"{self.weights_per_dof} weights), got {tuple(w.shape)}"
            )
        for name, value in (("q0", q0), ("qd0", qd0)):
            if value.shape != (w.shape[0], self.dof):
                raise ValueError(
                    f"TorchProDMP: {name} must have shape (B, dof) = ({w.shape[0]}, {self.dof}), "
                    f"got {tuple(value.shape)}"
                )
            if value.dtype != self.basis_pos.dtype:
                raise ValueError(
                    f"TorchProDMP: {name} ({value.dtype}) must have the module's dtype "
                    f"{self.basis_pos.dtype}; cast it or call .to(dtype) on the module"
                )
        if w.dtype != self.basis_pos.dtype:
            raise ValueError(
                f"TorchProDMP: w ({w.dtype}) must have the module's dtype {self.basis_pos.dtype}; "
                "cast it or call .to(dtype) on the module"
            )
        weights = w.reshape(-1, self.dof, self.weights_per_dof).mT  # (B, weights_per_dof, dof)
        forced_pos = self.basis_pos @ weights  # (B, T + 1, dof); row 0 is t_0
        forced_vel = self.basis_vel @ weights
        c1, c2 = boundary_coefficients(
            self.homogeneous_pos[0],
            self.homogeneous_vel[0],
            q0 - forced_pos[:, 0],
            qd0 - forced_vel[:, 0],
        )
        y_pos, y_vel = self.homogeneous_pos[1:], self.homogeneous_vel[1:]  # (T, 2)
        c1, c2 = c1.unsqueeze(1), c2.unsqueeze(1)  # (B, 1, dof)
        q_des = y_pos[:, :1] * c1 + y_pos[:, 1:] * c2 + forced_pos[:, 1:]
        qd_des = y_vel[:, :1] * c1 + y_vel[:, 1:] * c2 + forced_vel[:, 1:]
        return torch.cat((q_des, qd_des), dim=-1)


def torch_primitive(mp: ProMP | ProDMP, dtype: torch.dtype | None = None) -> nn.Module:
    """The differentiable generator on the basis of ``mp`` (an episodic env's ``.mp``):
    :class:`TorchProMP` for a ``ProMP``, :class:`TorchProDMP` for a ``ProDMP``; called as
    ``module(w (B, d_w), q0 (B, dof), qd0 (B, dof)) -> (B, T, 2 dof)``."""
    if isinstance(mp, ProMP):
        return TorchProMP(mp, dtype)
    if isinstance(mp, ProDMP):
        return TorchProDMP(mp, dtype)
    raise TypeError(
        f"torch_primitive: expected an et_envs.movement.ProMP or ProDMP, got {type(mp).__name__}"
    )


class TorchDMP(nn.Module):
    """Batched, differentiable rollout of one ``et_envs.movement.DMP``.

    Buffers ``basis_pos`` and ``basis_vel`` ``(n_steps, 3 + n_basis)`` are copies of the NumPy
    DMP's exact responses of its Euler integrator to the per-joint inputs
    ``[y0, yd0, g, (g - y0) w_1, ..., (g - y0) w_n]`` (see that module), so both integrate the
    same system.

    Args:
        dmp: the et_envs DMP whose responses to use.
        dtype: dtype of the buffers; ``None`` means ``torch.get_default_dtype()``.
    """

    basis_pos: Tensor
    basis_vel: Tensor

    def __init__(self, dmp: DMP, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if not isinstance(dmp, DMP):
            raise TypeError(f"TorchDMP: expected an et_envs.movement.DMP, got {type(dmp)}")
        dtype = torch.get_default_dtype() if dtype is None else dtype
        self.dof, self.n_basis, self.n_steps = int(dmp.dof), int(dmp.n_basis), int(dmp.n_steps)
        self.register_buffer("basis_pos", torch.tensor(dmp.basis_pos.copy(), dtype=dtype))
        self.register_buffer("basis_vel", torch.tensor(dmp.basis_vel.copy(), dtype=dtype))

    @property
    def num_weights(self) -> int:
        return self.dof * self.n_basis

    def forward(self, goal: Tensor, w: Tensor, y0: Tensor, yd0: Tensor) -> tuple[Tensor, Tensor]:
        """Positions and velocities, each ``(B, n_steps, dof)``, at ``t_k = k dt``.

        Args:
            goal, y0, yd0: ``(B, dof)``: goal, start position, start velocity (per second).
            w: ``(B, dof * n_basis)``, joint-major forcing weights.
        """
        batch = goal.shape[0]
        for name, value in (("goal", goal), ("y0", y0), ("yd0", yd0)):
            if value.shape != (batch, self.dof):
                raise ValueError(
                    f"TorchDMP: {name} must have shape (B, dof) = ({batch}, {self.dof}), "
                    f"got {tuple(value.shape)}"
                )
        if w.shape != (batch, self.num_weights):
            raise ValueError(
                f"TorchDMP: w must have shape (B, {self.num_weights}), got {tuple(w.shape)}"
            )
        weights = w.reshape(batch, self.dof, self.n_basis)
        inputs = torch.cat(
            (torch.stack((y0, yd0, goal), dim=-1), (goal - y0).unsqueeze(-1) * weights), dim=-1
        )  # (B, dof, 3 + n_basis)
        return (inputs @ self.basis_pos.mT).mT, (inputs @ self.basis_vel.mT).mT
