"""git_commit: the commit a figure came from, and whether code differed from it."""

import subprocess
from pathlib import Path

import pytest

from benchmarks import provenance


def _git(root: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    _git(tmp_path, "init", "-q")
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "benchmarks" / "report.py").write_text("x = 1\n")
    (tmp_path / "benchmarks" / "results" / "README.md").write_text("study\n")
    _git(tmp_path, "add", "-A")
    _git(tmp_path, "commit", "-q", "-m", "first")
    return tmp_path


def test_clean_tree_gives_the_short_head(repo):
    assert provenance.git_commit(repo) == _git(repo, "rev-parse", "--short", "HEAD")


def test_results_do_not_make_the_code_dirty(repo):
    (repo / "benchmarks" / "results" / "seed1").mkdir()
    (repo / "benchmarks" / "results" / "seed1" / "progress.csv").write_text("env_steps\n")
    (repo / "benchmarks" / "results" / "README.md").write_text("study, regenerated\n")
    assert not provenance.git_commit(repo).endswith("+dirty")


@pytest.mark.parametrize("change", ["modified", "untracked"])
def test_code_changes_make_it_dirty(repo, change):
    if change == "modified":
        (repo / "benchmarks" / "report.py").write_text("x = 2\n")
    else:
        (repo / "benchmarks" / "new_module.py").write_text("y = 1\n")
    assert provenance.git_commit(repo) == _git(repo, "rev-parse", "--short", "HEAD") + "+dirty"


def test_outside_a_repository_it_says_unknown(tmp_path, monkeypatch):
    # git must not find a repository above tmp_path (a TMPDIR inside a checkout would)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert provenance.git_commit(tmp_path) == "unknown"
