"""The id table of the suite, its lookup, and its registration with Gymnasium.

Every id is described by an :class:`EnvRecord` (family, variant, step-based or episodic, the
paired id of the other kind); use :func:`env_record` instead of parsing id strings::

    record = env_record("ET/Reacher5d-sparse-episodic-v0")
    record.family, record.variant, record.episodic   # "Reacher5d", "sparse", True
    record.step_id                                   # "ET/Reacher5d-sparse-v0"
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import gymnasium

#: an EpisodicEnv, or a ReplanningEnv when ``replan_every`` is given
EPISODIC_ENTRY_POINT = "et_envs.replanning:make_episodic_env"

#: family -> (step env entry point, reward variants in id order)
FAMILIES: dict[str, tuple[str, tuple[str, ...]]] = {
    "Reacher5d": ("et_envs.tasks.reacher5d:Reacher5dEnv", ("dense", "sparse")),
    "BoxPush": ("et_envs.tasks.box_push:BoxPushEnv", ("dense", "sparse")),
    "HopperJump": ("et_envs.tasks.hopper_jump:HopperJumpEnv", ("markov", "nonmarkov")),
}

#: Per-family movement-primitive and PD-controller defaults of the episodic variants (TASKS.md).
#: The reference suite's ProDMP variants use these same values; the other ProDMP options are
#: the defaults of :class:`et_envs.movement.ProDMP` (``shared/reference/prodmp_reference.json``).
_MOVEMENT = {
    "Reacher5d": {"bandwidth_factor": 3.0, "kp": 1.0, "kd": 0.1},
    "HopperJump": {"bandwidth_factor": 3.0, "kp": 1.0, "kd": 0.1},
    "BoxPush": {
        "bandwidth_factor": 2.0,
        "kp": (1.2, 1.2, 1.2, 1.2, 0.5, 0.3, 0.1),
        "kd": (0.1, 0.1, 0.1, 0.1, 0.06, 0.05, 0.03),
    },
}


#: The reference suite's ProDMP replanning configuration (its BoxPushingDenseReplan), as make
#: kwargs of the task's episodic ids: ``gymnasium.make(id, **REPLANNING_PRESETS["BoxPush"])``.
REPLANNING_PRESETS: dict[str, dict] = {
    "BoxPush": {
        "mp": "prodmp",
        "replan_every": 25,
        "max_plans": 4,
        "bandwidth_factor": 3.0,
        "weight_scale": 0.3,
        "goal_scale": 0.3,  # no effect with disable_goal; kept equal to the reference's
        "auto_scale_basis": True,
        "disable_goal": True,
    },
}


@dataclass(frozen=True)
class EnvRecord:
    """One registered id of the suite.

    Attributes:
        id: the Gymnasium id, e.g. ``"ET/BoxPush-dense-episodic-v0"``.
        family: the task, ``"Reacher5d"``, ``"BoxPush"`` or ``"HopperJump"``.
        variant: the reward variant: ``"dense"`` / ``"sparse"`` or ``"markov"`` / ``"nonmarkov"``.
        episodic: whether the id is the episodic (ProMP) env rather than the step-based one.
        step_id, episodic_id: the step-based and the episodic id of this family and variant.
        entry_point: what Gymnasium constructs (``"module:Class"``).
        kwargs: the constructor kwargs registered with the id (read-only).
    """

    id: str
    family: str
    variant: str
    episodic: bool
    step_id: str
    episodic_id: str
    entry_point: str
    kwargs: MappingProxyType[str, Any] = field(repr=False)


def _records() -> dict[str, EnvRecord]:
    records = {}
    for episodic in (False, True):
        for family, (step_entry_point, variants) in FAMILIES.items():
            for variant in variants:
                step_id = f"ET/{family}-{variant}-v0"
                episodic_id = f"ET/{family}-{variant}-episodic-v0"
                if episodic:
                    entry_point = EPISODIC_ENTRY_POINT
                    kwargs = {"task": step_entry_point, "reward": variant, **_MOVEMENT[family]}
                else:
                    entry_point, kwargs = step_entry_point, {"reward": variant}
                env_id = episodic_id if episodic else step_id
                records[env_id] = EnvRecord(
                    id=env_id,
                    family=family,
                    variant=variant,
                    episodic=episodic,
                    step_id=step_id,
                    episodic_id=episodic_id,
                    entry_point=entry_point,
                    kwargs=MappingProxyType(kwargs),
                )
    return records


#: id -> its record, step-based ids first, in the order of :data:`ENV_IDS`.
RECORDS: MappingProxyType[str, EnvRecord] = MappingProxyType(_records())

STEP_IDS: tuple[str, ...] = tuple(i for i, record in RECORDS.items() if not record.episodic)
EPISODIC_IDS: tuple[str, ...] = tuple(i for i, record in RECORDS.items() if record.episodic)
ENV_IDS: tuple[str, ...] = STEP_IDS + EPISODIC_IDS

#: step-based id -> (entry point, constructor kwargs)
STEP_ENVS: dict[str, tuple[str, dict]] = {
    i: (RECORDS[i].entry_point, dict(RECORDS[i].kwargs)) for i in STEP_IDS
}
#: episodic id -> constructor kwargs of et_envs.replanning.make_episodic_env
EPISODIC_ENVS: dict[str, dict] = {i: dict(RECORDS[i].kwargs) for i in EPISODIC_IDS}


def env_record(env_id: str) -> EnvRecord:
    """The record of a suite id; ``ValueError`` naming the known ids for anything else."""
    try:
        return RECORDS[env_id]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown et_envs id {env_id!r}; known ids: {', '.join(ENV_IDS)}"
        ) from None


def register_all() -> None:
    """Register every id of the suite (idempotent)."""
    for env_id, record in RECORDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=record.entry_point, kwargs=dict(record.kwargs)
            )
