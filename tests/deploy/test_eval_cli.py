"""`scenaug eval` scores a saved policy exactly as it was scored during training."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
import torch

from scenaug.common.config.sections import load_config, to_dict
from scenaug.common.errors import CheckpointError
from scenaug.common.runs import RunPaths
from scenaug.deploy.cli import main
from scenaug.deploy.evaluate import load_policy
from scenaug.deploy.train.serial import SerialTrainer
from scenaug.common.checkpoint import save_checkpoint

torch.set_num_threads(1)

TINY = [
    "env.max_steps=20", "env.eval_max_steps=30", "warmup.pid_episodes=1", "replay.min_size=16",
    "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=60", "train.steps=60",
    "schedule.mode=ratio",  # updates from the first step after the warm-up: the policy is scored (never untrained)
]  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> SerialTrainer:
    root = tmp_path_factory.mktemp("runs")
    cfg = load_config("sac_saug", [*TINY, f'train.run_dir="{root}"', 'train.run_id="r"'])
    trainer = SerialTrainer(cfg, RunPaths(root, "r"), out=io.StringIO())
    trainer.run()
    return trainer


def _eval_json(path: Path, out: Path, *extra: str) -> dict:
    assert main(["eval", str(path), "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


@pytest.mark.slow
def test_checkpoint_scores_equal_the_trainers_last_evaluation(trained: SerialTrainer, tmp_path: Path) -> None:
    got = _eval_json(trained.paths.checkpoint, tmp_path / "s.json")
    assert trained.last_report is not None
    assert {k: v["score"] for k, v in got["tasks"].items()} == trained.last_report.scores()
    assert got["mean_score"] == trained.last_report.mean_score


@pytest.mark.slow
def test_policy_file_and_overrides(trained: SerialTrainer, tmp_path: Path) -> None:
    """A best.pt-style policy file loads, and --set changes the evaluation (a longer T_max)."""
    best = tmp_path / "best.pt"
    save_checkpoint(best, {
        "kind": "scenaug-policy", "policy": trained.algo.policy_weights(), "policy_version": 3,
        "config": to_dict(trained.cfg),
    })  # fmt: skip
    policy, cfg, meta = load_policy(best, ["env.eval_max_steps=50"])
    assert cfg.env.eval_max_steps == 50 and meta == {"policy_version": 3}
    same = _eval_json(best, tmp_path / "a.json")
    assert {k: v["score"] for k, v in same["tasks"].items()} == trained.last_report.scores()
    longer = _eval_json(best, tmp_path / "b.json", "--set", "env.eval_max_steps=50")
    steps = [t["steps"] for t in longer["tasks"].values()]
    assert max(steps) <= 50 and all(len(t["trajectory"]) == t["steps"] + 1 for t in longer["tasks"].values())


@pytest.mark.slow
def test_foreign_and_mismatched_checkpoints_are_one_line_errors(trained: SerialTrainer, tmp_path: Path) -> None:
    alien = tmp_path / "alien.pt"
    save_checkpoint(alien, {"kind": "something-else"})
    with pytest.raises(CheckpointError, match="not a scenaug checkpoint"):
        load_policy(alien)
    wrong = tmp_path / "wrong.pt"
    save_checkpoint(wrong, {
        "kind": "scenaug-policy", "policy": trained.algo.policy_weights(),
        "config": to_dict(load_config("sac_saug", ["network.hidden_units=32"])),
    })  # fmt: skip
    with pytest.raises(CheckpointError, match="wrong.pt"):
        load_policy(wrong)
