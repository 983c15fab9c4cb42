"""The id table of the suite and its registration with Gymnasium."""

from __future__ import annotations

import gymnasium

#: step-based id -> (entry point, constructor kwargs)
STEP_ENVS: dict[str, tuple[str, dict]] = {
    "ET/Reacher5d-dense-v0": ("et_envs.tasks.reacher5d:Reacher5dEnv", {"reward": "dense"}),
    "ET/Reacher5d-sparse-v0": ("et_envs.tasks.reacher5d:Reacher5dEnv", {"reward": "sparse"}),
    "ET/BoxPush-dense-v0": ("et_envs.tasks.box_push:BoxPushEnv", {"reward": "dense"}),
    "ET/BoxPush-sparse-v0": ("et_envs.tasks.box_push:BoxPushEnv", {"reward": "sparse"}),
    "ET/HopperJump-markov-v0": ("et_envs.tasks.hopper_jump:HopperJumpEnv", {"reward": "markov"}),
    "ET/HopperJump-nonmarkov-v0": (
        "et_envs.tasks.hopper_jump:HopperJumpEnv",
        {"reward": "nonmarkov"},
    ),
}

#: Per-task movement-primitive and PD-controller defaults of the episodic variants (TASKS.md).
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

#: episodic id -> constructor kwargs of et_envs.replanning.make_episodic_env (an EpisodicEnv,
#: or a ReplanningEnv when ``replan_every`` is given)
EPISODIC_ENVS: dict[str, dict] = {
    step_id.replace("-v0", "-episodic-v0"): {
        "task": entry_point,
        **kwargs,
        **_MOVEMENT[step_id.split("/")[1].split("-")[0]],
    }
    for step_id, (entry_point, kwargs) in STEP_ENVS.items()
}

EPISODIC_ENTRY_POINT = "et_envs.replanning:make_episodic_env"

STEP_IDS: tuple[str, ...] = tuple(STEP_ENVS)
EPISODIC_IDS: tuple[str, ...] = tuple(EPISODIC_ENVS)
ENV_IDS: tuple[str, ...] = STEP_IDS + EPISODIC_IDS


def register_all() -> None:
    """Register every id of the suite (idempotent)."""
    for env_id, (entry_point, kwargs) in STEP_ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=kwargs)
    for env_id, kwargs in EPISODIC_ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=EPISODIC_ENTRY_POINT, kwargs=kwargs)
