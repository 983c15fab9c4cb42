"""Where a figure comes from: command, machine, versions, date (printed with every benchmark)."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

PACKAGES = ("numpy", "mujoco", "gymnasium", "torch", "stable-baselines3", "et-envs", "et-agent")
REPO_ROOT = Path(__file__).resolve().parents[1]
# Results are what the code produces, not what it is: unfinished run folders (committed only
# when done) and regenerated reports must not mark the code that made them as changed.
RESULTS_PATHSPEC = ":(exclude)benchmarks/results"


def git_commit(root: Path = REPO_ROOT) -> str:
    """The HEAD commit of the repository at ``root``, or ``unknown``.

    ``+dirty`` is appended when anything outside ``benchmarks/results/`` differs from HEAD
    (modified, staged or untracked files).
    """
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # never take the index lock
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", ".", RESULTS_PATHSPEC],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed versions of ``packages`` (``-`` for the missing ones), plus Python."""
    found = {"python": platform.python_version()}
    for name in packages:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "-"
    return found


def machine() -> str:
    """One line describing this machine: OS, processor, cores visible to us."""
    return f"{platform.system()} {platform.release()}, {cpu()}"


def cpu() -> str:
    """This machine's processor and the cores visible to us, as :func:`machine` ends."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {len(os.sched_getaffinity(0))} cores"


def cpu_of(machine_line: str) -> str:
    """The :func:`cpu` part of a :func:`machine` line (a run attempt's record): the same on
    two machines with the same processor and cores whatever their kernels."""
    return machine_line.split(", ", 1)[-1]


def command_line(module: str) -> str:
    """How this process was started, as ``python -m <module> <args>``."""
    return " ".join(["python", "-m", module, *sys.argv[1:]])


def header(title: str, command: str) -> str:
    """A markdown header block naming the command, machine, versions, commit and date."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    pinned = ", ".join(f"{k} {v}" for k, v in versions().items())
    return (
        f"# {title}\n\n"
        f"- command: `{command}`\n- machine: {machine()}\n- versions: {pinned}\n"
        f"- commit: {git_commit()}\n- date: {stamp}\n"
    )
