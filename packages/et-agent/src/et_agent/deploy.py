"""A trained policy as a small deployable artefact: context -> MP weights.

``save_policy`` writes ``policy.safetensors`` (the policy network's tensors; safetensors cannot
carry code) and ``policy.json`` (what is needed to rebuild it). ``load_policy`` needs neither the
world model nor the training code: only the policy network of :mod:`et_agent.policy`.
"""

from __future__ import annotations

import json
from pathlib import Path

from safetensors.torch import load_file, save_file

from et_agent.checkpoint import atomic_write
from et_agent.policy import GaussianPolicy, NumpyPolicy, PolicyConfig

WEIGHTS_FILE, META_FILE = "policy.safetensors", "policy.json"


def save_policy(out_dir: Path, policy: GaussianPolicy, task: str) -> Path:
    """Write the policy into ``out_dir`` (atomically); returns the weights file's path."""
    out_dir = Path(out_dir)
    meta = {
        "task": task,
        "context_dim": policy.context_dim,
        "action_dim": policy.action_dim,
        "policy_config": {
            k: list(v) if isinstance(v, tuple) else v for k, v in policy.config.__dict__.items()
        },
    }
    tensors = {k: v.detach().contiguous() for k, v in policy.state_dict().items()}
    for name, write in (
        (WEIGHTS_FILE, lambda p: save_file(tensors, str(p))),
        (META_FILE, lambda p: p.write_text(json.dumps(meta, indent=2) + "\n")),
    ):
        atomic_write(out_dir / name, write)
    return out_dir / WEIGHTS_FILE


class DeployedPolicy(NumpyPolicy):
    """``policy(context) -> weights``: the mean of the trained Gaussian, as NumPy.

    ``policy(context)`` takes ``(d_c,)`` or ``(B, d_c)`` and returns float64 MP weights of the
    same leading shape (:class:`~et_agent.policy.NumpyPolicy`).

    Attributes:
        task: the episodic env id the policy was trained on (execute its weights there).
        network: the underlying :class:`GaussianPolicy` (for ``distribution`` / sampling).
    """

    def __init__(self, network: GaussianPolicy, task: str) -> None:
        self.network = network.eval()
        self.task = task
        super().__init__(self.network.mean_action)


def load_policy(path: Path | str) -> DeployedPolicy:
    """Load a policy saved by training (``path``: the run directory or its ``policy.safetensors``).

    Raises:
        FileNotFoundError: no policy files at ``path``.
        ValueError: the files do not describe a consistent policy.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    weights_path, meta_path = folder / WEIGHTS_FILE, folder / META_FILE
    for needed in (weights_path, meta_path):
        if not needed.is_file():
            raise FileNotFoundError(
                f"load_policy: {needed} not found (expected {WEIGHTS_FILE} + {META_FILE})"
            )
    try:
        meta = json.loads(meta_path.read_text())
        config = PolicyConfig(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in meta["policy_config"].items()}
        )
        network = GaussianPolicy(int(meta["context_dim"]), int(meta["action_dim"]), config)
        network.load_state_dict(load_file(str(weights_path)))
    except (KeyError, TypeError, ValueError, RuntimeError, json.JSONDecodeError) as error:
        raise ValueError(f"load_policy: {folder} does not hold a valid policy: {error}") from error
    return DeployedPolicy(network, meta["task"])
