"""The interface every movement primitive of the suite offers, and selection by name.

The episodic envs only need what :class:`MovementPrimitive` lists, so they take any of the
primitives in :data:`MOVEMENT_PRIMITIVES` (``mp="promp"`` or ``mp="prodmp"``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from et_envs.movement.prodmp import ProDMP
from et_envs.movement.promp import ProMP


class MovementPrimitive(Protocol):
    """A trajectory generator linear in its flat weight vector.

    Attributes: ``dof`` joints, ``T`` control steps of ``dt`` seconds, ``num_weights`` weights.
    """

    dof: int
    T: int
    dt: float

    @property
    def num_weights(self) -> int: ...

    def trajectory(
        self, w: np.ndarray, q0: np.ndarray, qd0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(q_des, qd_des)``, each ``(T, dof)``, at ``t_k = k dt`` for the start ``(q0, qd0)``."""
        ...


#: name -> class; the constructor takes ``dof``, ``T``, ``dt`` and the class's options.
MOVEMENT_PRIMITIVES: dict[str, type] = {"promp": ProMP, "prodmp": ProDMP}

_GIVEN_BY_THE_TASK = ("dof", "T", "dt")


def primitive_options(name: str) -> tuple[str, ...]:
    """The options (constructor fields other than ``dof``, ``T``, ``dt``) of primitive ``name``."""
    cls = primitive_class(name)
    return tuple(
        f.name for f in dataclasses.fields(cls) if f.init and f.name not in _GIVEN_BY_THE_TASK
    )


def primitive_class(name: str) -> type:
    """The class registered as ``name``; ``ValueError`` listing the names otherwise."""
    if name not in MOVEMENT_PRIMITIVES:
        allowed = sorted(MOVEMENT_PRIMITIVES)
        raise ValueError(f"unknown movement primitive {name!r}; allowed: {allowed}")
    return MOVEMENT_PRIMITIVES[name]


def split_primitive_options(
    name: str, kwargs: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split ``kwargs`` into the options of primitive ``name`` and the rest.

    An option that belongs to another primitive only raises ``TypeError`` naming the primitive
    it belongs to and the options ``name`` takes (instead of reaching the step env as an
    unknown constructor argument).
    """
    own = set(primitive_options(name))
    others = {
        option: other
        for other in MOVEMENT_PRIMITIVES
        if other != name
        for option in primitive_options(other)
        if option not in own
    }
    misplaced = sorted(key for key in kwargs if key in others)
    if misplaced:
        owners = ", ".join(f"{key} ({others[key]})" for key in misplaced)
        raise TypeError(
            f"options {owners} do not apply to mp={name!r}; its options are {sorted(own)}"
        )
    options = {key: value for key, value in kwargs.items() if key in own}
    rest = {key: value for key, value in kwargs.items() if key not in own}
    return options, rest


def make_primitive(name: str, dof: int, T: int, dt: float, **options: Any) -> MovementPrimitive:
    """Build primitive ``name`` for ``dof`` joints and ``T`` steps of ``dt`` seconds."""
    return primitive_class(name)(dof=dof, T=T, dt=dt, **options)
