"""Where an agent computes: the ``device`` option of ``et-train`` and ``bb-trpl``.

``"cpu"`` (the default: bitwise reproducible and resumable), ``"cuda"`` / ``"cuda:N"``, or
``"auto"`` (CUDA when ``torch.cuda.is_available()``, else the CPU). The agent keeps its
networks, episode buffer and random generator on that device; only the env's contexts and MP
weights cross to the host, once per episode.
"""

from __future__ import annotations

import re

import torch

_NAME = re.compile(r"cpu|auto|cuda(:\d+)?")


def check_device(name: object, owner: str) -> None:
    """A ``ValueError`` naming ``owner`` (e.g. ``"TrainConfig.device"``) unless ``name`` is a
    device name of the module docstring."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"{owner} must be 'cpu', 'cuda', 'cuda:N' or 'auto', got {name!r}")


def resolve_device(name: str) -> torch.device:
    """The torch device ``name`` means here.

    Raises:
        ValueError: ``name`` is not a device name, or names CUDA on a machine without it.
    """
    check_device(name, "device")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(
            f"device {name!r}: this machine has no CUDA device (torch {torch.__version__}); "
            "use 'cpu' or 'auto'"
        )
    return torch.device(name)
