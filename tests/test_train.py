"""et_agent.train: training runs end to end, their artefacts, resume, checkpoints, divergence."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch
from env_ids import REACHER
from tiny import TINY_MODEL, tiny

from et_agent.checkpoint import CheckpointError, load_checkpoint
from et_agent.cli import train_main
from et_agent.config import ConfigError
from et_agent.train import TrainingDiverged, build, train

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_short_run_end_to_end_writes_every_artefact(tmp_path):
    summary = train(tiny(), tmp_path, progress=False)
    assert summary["finished"] and summary["env_steps"] == 30 * 200
    for name in (
        "config.json",
        "progress.csv",
        "checkpoint.pt",
        "policy.safetensors",
        "policy.json",
        "summary.json",
        "learning_curve.png",
    ):
        assert (tmp_path / name).is_file(), name
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["iteration"]) for r in rows] == [0, 4, 8, 12, 16, 18]
    for column in (
        "env_steps",
        "wall_s",
        "eval_return",
        "eval_success",
        "model_loss",
        "policy_loss",
        "tr_loss_mean",
        "mean_projected",
        "eval_distance",
    ):
        assert column in rows[-1], column
    assert np.isfinite(float(rows[-1]["model_loss"]))


def test_progress_bar_counts_the_seed_phase_then_training(tmp_path, capsys):
    train(tiny(), tmp_path, progress=True, stop_after=1)
    err = capsys.readouterr().err.replace("\r", "\n")
    seed_lines = [line for line in err.splitlines() if "seed phase" in line]
    training = [line for line in err.splitlines() if "episodic-v0 training" in line]
    assert seed_lines and training
    assert "12 episodes, then 3 model updates" in seed_lines[0]
    assert "2400/6000" in seed_lines[-1]  # the seed phase's 12 episodes of 200 steps
    assert "seed phase" not in "".join(training) and "2600/6000" in training[-1]


def test_a_refused_budget_leaves_no_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        train_main(["--task", REACHER, "--env-steps", "4000", "--out", str(out)])
    assert error.value.code == 2 and "n_seed" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("mp", ["promp", "prodmp"])
def test_resumed_training_equals_uninterrupted_training(tmp_path, mp):
    config = tiny(mp=mp)
    train(config, tmp_path / "straight", progress=False)
    train(config, tmp_path / "resumed", progress=False, stop_after=7)
    partial = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    assert partial["iteration"] == 7
    train(config, tmp_path / "resumed", progress=False, resume=True)
    a = load_checkpoint(tmp_path / "straight" / "checkpoint.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    for part in ("policy", "old_policy", "model"):
        for name, tensor in a[part].items():
            assert torch.equal(tensor, b[part][name]), f"{part}.{name}"
    for name in ("weights", "qd0", "returns"):
        assert torch.equal(a["buffer"][name], b["buffer"][name]), name

    def returns(run):
        return [r["eval_return"] for r in csv.DictReader((tmp_path / run / "progress.csv").open())]

    assert returns("straight") == returns("resumed")


def test_existing_checkpoint_needs_resume_and_the_same_config(tmp_path):
    config = tiny()
    train(config, tmp_path, progress=False, stop_after=1)
    with pytest.raises(CheckpointError, match="resume"):
        train(config, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="different configuration"):
        train(dataclasses.replace(config, seed=5), tmp_path, progress=False, resume=True)


def test_corrupt_checkpoint_raises_a_clear_error(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        train(tiny(), tmp_path, progress=False, resume=True)


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    import et_agent.agent as train_module

    config = tiny()
    train(config, tmp_path, progress=False, stop_after=2)
    good = load_checkpoint(tmp_path / "checkpoint.pt")
    monkeypatch.setattr(train_module, "fit_step", lambda *a, **k: {"loss": float("nan")})
    with pytest.raises(TrainingDiverged, match="last good checkpoint"):
        train(config, tmp_path, progress=False, resume=True)
    kept = load_checkpoint(tmp_path / "checkpoint.pt")
    assert kept["iteration"] == good["iteration"] == 2


def test_budget_below_the_seed_phase_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="n_seed"):
        train(tiny(env_steps=200 * 12), tmp_path, progress=False)


@pytest.mark.parametrize(
    "overrides",
    [
        dict(update="entropy-backprop"),
        dict(update="trust-region-reinforce"),
        dict(model=dataclasses.replace(TINY_MODEL, predict_states=False)),
    ],
    ids=["no-trust-region", "reinforce", "no-state-head"],
)
def test_ablations_train(tmp_path, overrides):
    summary = train(tiny(env_steps=200 * 16, **overrides), tmp_path, progress=False)
    assert summary["finished"] and np.isfinite(summary["final"]["eval_return"])


def test_build_refuses_a_state_reward_head_without_the_tasks_state_return():
    config = tiny(model=dataclasses.replace(TINY_MODEL, return_head="state-reward"))
    with pytest.raises(ConfigError, match="does not know.*python -m benchmarks run"):
        build(config)


def final_tip_distance(context, desired, states):
    """The reacher's final distance term, as a state return (benchmarks has the real one)."""
    assert states.shape[1:] == (200, 12)
    return {
        "final_distance": -200 * torch.linalg.vector_norm(states[:, -2, 10:12] - context, dim=-1)
    }


def test_train_takes_the_state_return_a_state_reward_head_needs_and_resumes_with_it(tmp_path):
    config = tiny(model=dataclasses.replace(TINY_MODEL, return_head="state-reward"))
    kwargs = dict(progress=False, state_return=final_tip_distance)
    summary = train(config, tmp_path / "straight", **kwargs)
    assert summary["env_steps"] == config.env_steps
    train(config, tmp_path / "resumed", stop_after=7, **kwargs)
    train(config, tmp_path / "resumed", resume=True, **kwargs)
    a = load_checkpoint(tmp_path / "straight" / "checkpoint.pt")["model"]
    b = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")["model"]
    assert "residual_norm.mean" in a and a.keys() == b.keys()
    for name, tensor in a.items():
        assert torch.equal(tensor, b[name]), name
