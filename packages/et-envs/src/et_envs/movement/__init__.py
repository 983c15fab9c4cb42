"""Movement primitives and tracking control shared by every episodic task."""

from et_envs.movement.dmp import DMP
from et_envs.movement.pd import PDController
from et_envs.movement.promp import ProMP

__all__ = ["DMP", "PDController", "ProMP"]
