"""`scenaug train --seeds K` (deploy/train/multiseed.py): K runs in one process, each a run of its own.

Member k is compared with the single serial trainer of seed S + k, not with
itself: during the PID warm-up their transitions are identical row for row;
after it, their learners agree to float precision (tests/learner/stacked/test_stacked.py
checks the update itself). Runs are tiny, as in test_train.py.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import ConfigError
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.members import MEMBERS_FILE, member_config
from scenaug.deploy.train.multiseed import MultiSeedTrainer
from scenaug.deploy.train.serial import SerialTrainer
from scenaug.deploy.train.state import read_trainer_state
from scenaug.common.checkpoint import load_checkpoint
from scenaug.common.algorithms.sac.learning import DelayedSAC
from tests.deploy.train.test_train import TINY, state_equal

torch.set_num_threads(1)


def tiny(tmp_path: Path, *extra: str, preset: str = "sac_saug") -> Config:
    return load_config(preset, [*TINY, f'train.run_dir="{tmp_path}"', 'train.run_id="r"', *extra])


def stacked(cfg: Config, seeds: list[int], resume: bool = False) -> MultiSeedTrainer:
    return MultiSeedTrainer(cfg, RunPaths(Path(cfg.train.run_dir), cfg.train.run_id).ensure(), seeds, resume,
                            out=io.StringIO())  # fmt: skip


def single_of(cfg: Config, seed: int, tmp_path: Path) -> SerialTrainer:
    """The single run that member ``seed`` must reproduce: the member's own config
    (its seed, the lockstep schedule), in a directory of its own."""
    member = member_config(cfg, seed, tmp_path / "single")
    return SerialTrainer(member, RunPaths(Path(member.train.run_dir), member.train.run_id), out=io.StringIO())


def replay_rows(state: dict[str, object]) -> np.ndarray:
    return np.asarray(state["table"])


@pytest.mark.slow
@pytest.mark.parametrize("worlds", [1, 2])
def test_member_k_reproduces_the_single_run_of_seed_s_plus_k_through_the_warmup(tmp_path: Path, worlds: int) -> None:
    cfg = tiny(tmp_path, "warmup.pid_episodes=6", f"runtime.worlds_per_actor={worlds}", "train.steps=100000")
    trainer = stacked(cfg, [3, 4, 5])
    singles = {s: single_of(cfg, s, tmp_path / f"s{s}") for s in (3, 5)}
    steps = 0
    while all(m.warmup() for m in trainer.members) and steps < 400:
        trainer.loop.step()
        for s in singles.values():
            s.loop.step()
        steps += 1
    assert steps > 40, "the warm-up must last long enough to cover several episode ends"
    for k, seed in ((0, 3), (2, 5)):
        single = singles[seed]
        member_rows = replay_rows(trainer.replay.member_state_dict(k))
        assert trainer.members[k].episodes == single.episodes > worlds
        np.testing.assert_array_equal(member_rows, replay_rows(single.replay.state_dict()))
    other = replay_rows(trainer.replay.member_state_dict(1))
    assert not np.array_equal(other[:50], replay_rows(trainer.replay.member_state_dict(0))[:50])


@pytest.mark.slow
def test_members_leave_the_warmup_on_their_own_episode_counts_and_then_train(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "warmup.pid_episodes=3", "train.steps=100000")
    trainer = stacked(cfg, [0, 1])
    while not any(not m.warmup() for m in trainer.members):
        trainer.loop.step()
    for _ in range(40):
        trainer.loop.step()
    updates = trainer.updates()
    assert all(u > 0 for u in updates)
    for m in trainer.members:  # one update per transition since its own warm-up ended, none before
        assert trainer.learner.updates(m.index) == m.schedule.updates_due


@pytest.mark.slow
def test_run_writes_every_member_in_the_single_run_format(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=80")
    trainer = stacked(cfg, [7, 8])
    assert trainer.run() == Status.SUCCESS
    root = tmp_path / "r"
    assert json.loads((root / MEMBERS_FILE).read_text()) == {"seeds": [7, 8]}
    for seed in (7, 8):
        member = root / f"seed-{seed}"
        for name in ("checkpoint.pt", "best.pt", "eval.jsonl", "eval.csv", "summary.json", "config.toml"):
            assert (member / name).is_file(), name
        saved = read_trainer_state(load_checkpoint(member / "checkpoint.pt"), member)
        assert saved.env_steps == 80 and [r["env_steps"] for r in saved.evals] == [40, 80]
        single = DelayedSAC(trainer.layout, cfg.network, cfg.sac, seed=0)
        single.load_state_dict(saved.algorithm)  # a member's learner is a single run's learner
        assert single.updates == trainer.learner.updates(seed - 7)
        assert load_checkpoint(member / "checkpoint.pt")["config"]["train"]["seed"] == seed


@pytest.mark.slow
def test_resume_restores_every_member_and_continues_deterministically(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=60", "train.checkpoint_interval=1000")
    first = stacked(cfg, [0, 1])
    stop = threading.Event()
    for _ in range(60):
        first.loop.step()
    first.save()
    shutil.copytree(tmp_path / "r", tmp_path / "copy" / "r")
    resumed = stacked(cfg, [0, 1], resume=True)
    for k in range(2):
        assert state_equal(resumed.learner.member_state_dict(k), first.learner.member_state_dict(k))
        assert resumed.members[k].episodes == first.members[k].episodes
        assert resumed.members[k].schedule.state_dict() == first.members[k].schedule.state_dict()
    again = stacked(tiny(tmp_path / "copy", "train.steps=60", "train.checkpoint_interval=1000"), [0, 1], resume=True)
    for _ in range(30):
        resumed.loop.step()
        again.loop.step()
    for k in range(2):
        assert state_equal(resumed.learner.member_state_dict(k), again.learner.member_state_dict(k))
    assert not stop.is_set()


def test_resume_refuses_other_seeds(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=20")
    stacked(cfg, [0, 1]).save()
    with pytest.raises(Exception, match=r"seeds \[0, 1\]"):
        stacked(cfg, [0, 1, 2], resume=True)


def test_only_delayed_sac_is_stacked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="delayed-SAC runs only"):
        stacked(tiny(tmp_path, preset="ddpg_sg"), [0, 1])


def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "scenaug.deploy.cli", "train", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


@pytest.mark.slow
def test_cli_trains_and_resumes_k_seeds_and_refuses_what_does_not_fit(tmp_path: Path) -> None:
    sets = [a for item in [*TINY, "train.steps=40"] for a in ("--set", item)]
    done = _cli(tmp_path, "--seeds", "2", "--seed", "10", "--run-id", "m", *sets)
    assert done.returncode == 0, done.stderr
    assert "seed 10: final test" in done.stdout and "seed 11: final test" in done.stdout
    more = _cli(tmp_path, "--resume", "runs/m", "--steps", "60")
    assert more.returncode == 0, more.stderr
    assert read_trainer_state(load_checkpoint(tmp_path / "runs/m/seed-11/checkpoint.pt"), "m").env_steps == 60
    wrong = _cli(tmp_path, "--resume", "runs/m", "--seeds", "3")
    assert wrong.returncode != 0 and "holds 2 seeds [10, 11]" in wrong.stderr
    huge = _cli(tmp_path, "--seeds", "50", "--set", "replay.capacity=100000000", "--run-id", "h")
    assert huge.returncode != 0 and "replay.capacity" in huge.stderr
    assert len([line for line in huge.stderr.strip().splitlines() if line.strip()]) == 1, huge.stderr


@pytest.mark.slow
def test_a_failed_checkpoint_write_is_one_line_and_stops_as_configured(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The run's checkpoint.pt cannot be replaced (a directory stands there, as a real
    OSError at the rename): one error line, the members' own checkpoints still written,
    and with runtime.max_checkpoint_failures = 1 a clean stop with FAILURE."""
    cfg = tiny(tmp_path, "train.steps=80", "runtime.max_checkpoint_failures=1")
    trainer = stacked(cfg, [0, 1])
    blocker = tmp_path / "r" / "checkpoint.pt"
    blocker.mkdir()
    (blocker / "keep").write_text("not a checkpoint")
    with caplog.at_level("ERROR"):
        assert trainer.run() == Status.FAILURE
    failed = [r for r in caplog.records if "checkpoint" in r.getMessage() and "failed" in r.getMessage()]
    assert len(failed) == 1, [r.getMessage() for r in caplog.records]
    assert trainer.env_steps == 40  # stopped at the first checkpoint interval, not at the budget
    assert (tmp_path / "r" / "seed-1" / "checkpoint.pt").is_file()
