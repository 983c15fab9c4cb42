"""PD tracking controller that turns a desired trajectory into step-env actions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PDController:
    """``a = clip(Kp (q_des - q) + Kd (qd_des - qd), low, high)``, in the step env's action units.

    Attributes:
        kp: proportional gains, shape ``(dof,)`` (action units per radian).
        kd: derivative gains, shape ``(dof,)`` (action units per radian/second).
        low, high: action bounds of the step env, shape ``(dof,)``.
    """

    kp: np.ndarray
    kd: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("kp", "kd", "low", "high"):
            value = np.array(getattr(self, name), dtype=np.float64, ndmin=1)
            value.setflags(write=False)
            arrays[name] = value
            object.__setattr__(self, name, value)
        shapes = {name: value.shape for name, value in arrays.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"PDController: kp, kd, low, high must share one shape, got {shapes}")
        if not all(np.isfinite(value).all() for value in arrays.values()):
            raise ValueError(f"PDController: kp, kd, low, high must be finite, got {arrays}")
        if np.any(arrays["kp"] < 0) or np.any(arrays["kd"] < 0):
            raise ValueError(f"PDController: gains must be >= 0, got kp={self.kp}, kd={self.kd}")
        if np.any(arrays["low"] > arrays["high"]):
            raise ValueError("PDController: low must not exceed high")

    def __call__(
        self, q_des: np.ndarray, qd_des: np.ndarray, q: np.ndarray, qd: np.ndarray
    ) -> np.ndarray:
        """Action for one step; every argument has shape ``(dof,)``."""
        return self.act(self.feedforward(q_des, qd_des), q, qd, np.empty_like(self.kp))

    def feedforward(self, q_des: np.ndarray, qd_des: np.ndarray) -> np.ndarray:
        """The trajectory's part of the law, ``Kp q_des + Kd qd_des``; any leading shape."""
        return self.kp * q_des + self.kd * qd_des

    def act(
        self, feedforward: np.ndarray, q: np.ndarray, qd: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """Write ``clip(feedforward - Kp q - Kd qd)`` into ``out`` (all ``(dof,)``) and return it.

        The split lets a rollout precompute the feedforward of a whole trajectory once; this
        per-step part is the hot loop of every episodic episode.
        """
        np.subtract(feedforward, self.kp * q, out=out)
        out -= self.kd * qd
        np.maximum(out, self.low, out=out)
        return np.minimum(out, self.high, out=out)
