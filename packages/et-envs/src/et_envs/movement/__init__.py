"""Movement primitives and tracking control shared by every episodic task."""

from et_envs.movement.dmp import DMP
from et_envs.movement.pd import PDController
from et_envs.movement.primitive import MOVEMENT_PRIMITIVES, MovementPrimitive, make_primitive
from et_envs.movement.prodmp import ProDMP
from et_envs.movement.promp import ProMP

__all__ = [
    "DMP",
    "MOVEMENT_PRIMITIVES",
    "MovementPrimitive",
    "PDController",
    "ProDMP",
    "ProMP",
    "make_primitive",
]
