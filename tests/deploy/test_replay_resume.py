"""A resumed serial run continues with its replay (learner/replay/snapshot.py), or says in one line
that it cannot: `scenaug train`, `scenaug train --seeds K` (so a study's resumes too).

Before: ``replay.save_with_checkpoint`` was false by default, so every resume started from an
empty replay without a word (a run's updates stood still at 2,078 from 4,000 to 6,000 steps).
Runs are tiny, as in test_train.py; ``replay.min_size`` is most of the first leg, so a resume
with an empty replay visibly makes fewer updates than the uninterrupted run.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest
import torch

from scenaug.common.config.sections import Config, load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.multiseed import MultiSeedTrainer
from scenaug.deploy.train.serial import SerialTrainer
from tests.deploy.train.test_train import TINY, state_equal

torch.set_num_threads(1)

N = 60
"""Env steps of the first leg; the resume goes on to 2N."""


def tiny(root: Path, *extra: str) -> Config:
    return load_config("sac_saug", [*TINY, "replay.min_size=40", f'train.run_dir="{root}"', 'train.run_id="r"',
                                    "train.eval_interval=1000", *extra])  # fmt: skip


def paths_of(cfg: Config) -> RunPaths:
    return RunPaths(Path(cfg.train.run_dir), cfg.train.run_id)


def serial(root: Path, steps: int, resume: bool = False, *extra: str) -> SerialTrainer:
    cfg = tiny(root, f"train.steps={steps}", *extra)
    return SerialTrainer(cfg, paths_of(cfg), resume=resume, out=io.StringIO())


def replay_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and "replay" in r.getMessage()]


@pytest.mark.slow
def test_a_resumed_run_has_its_replay_and_updates_as_an_uninterrupted_run(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    straight = serial(tmp_path / "straight", 2 * N)
    for _ in range(N):
        straight.loop.step()
    at_n = straight.algo.updates
    assert straight.run() == Status.SUCCESS
    first = serial(tmp_path / "resumed", N)
    assert first.run() == Status.SUCCESS
    assert first.algo.updates == at_n > 0  # the same run up to N
    assert paths_of(first.cfg).replay_snapshot.is_file()
    with caplog.at_level(logging.INFO, "scenaug"):
        resumed = serial(tmp_path / "resumed", 2 * N, resume=True)
    assert replay_warnings(caplog) == []
    assert len(resumed.replay) == len(first.replay) == N  # restored, row for row, with its sampling stream
    assert state_equal(resumed.replay.state_dict(), first.replay.state_dict())
    assert f"resumed at {N} env steps, {at_n} updates, {N} transitions in the replay" in caplog.text
    assert resumed.run() == Status.SUCCESS
    # The mid-episode env state is not in a checkpoint (the resume starts fresh episodes), so the
    # counts may differ by an episode's updates, not by the min_size - 1 steps an empty replay waits.
    gained, straight_gained = resumed.algo.updates - at_n, straight.algo.updates - at_n
    assert straight_gained > 0 and abs(gained - straight_gained) <= TINY_EPISODE_STEPS, (gained, straight_gained)


TINY_EPISODE_STEPS = 20
"""``env.max_steps`` of TINY: the T updates of one episode's end."""


@pytest.mark.parametrize("damage", ["missing", "damaged"])
def test_a_missing_or_damaged_replay_is_one_line_and_the_run_goes_on(
    damage: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    first = serial(tmp_path, N)
    first.run()
    first.save()  # a second save: the previous snapshot exists too, and both are unusable below
    snapshot = paths_of(first.cfg).replay_snapshot
    for path in (snapshot, snapshot.with_name("checkpoint.replay.prev.pt")):
        if damage == "missing":
            path.unlink()
        else:
            raw = bytearray(path.read_bytes())
            raw[len(raw) // 2 : len(raw) // 2 + 64] = bytes(64)
            path.write_bytes(bytes(raw))
    with caplog.at_level(logging.INFO, "scenaug"):
        resumed = serial(tmp_path, 2 * N, resume=True)
    (line,) = replay_warnings(caplog)
    assert "\n" not in line and "checkpoint.replay.pt" in line and "EMPTY replay" in line, line
    assert ("missing" if damage == "missing" else "damaged") in line, line
    assert len(resumed.replay) == 0
    assert resumed.run() == Status.SUCCESS and resumed.env_steps == 2 * N
    assert resumed.algo.updates > first.algo.updates  # it refilled and trained again


def test_a_checkpoint_that_falls_back_to_its_previous_one_takes_that_ones_replay(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    trainer = serial(tmp_path, 2 * N)
    for _ in range(N):
        trainer.loop.step()
    trainer.save()
    older = trainer.replay.state_dict()
    for _ in range(N):
        trainer.loop.step()
    trainer.save()
    ckpt = paths_of(trainer.cfg).checkpoint
    ckpt.write_bytes(ckpt.read_bytes()[:-100])  # the newest checkpoint torn: resume from checkpoint.prev.pt
    with caplog.at_level(logging.INFO, "scenaug"):
        resumed = serial(tmp_path, 2 * N, resume=True)
    assert resumed.env_steps == N and replay_warnings(caplog) == []
    assert state_equal(resumed.replay.state_dict(), older)  # checkpoint.replay.prev.pt, not the newer one


def test_persist_off_resumes_with_an_empty_replay_and_says_so(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    serial(tmp_path, N, False, "replay.persist=false").run()
    assert not paths_of(tiny(tmp_path)).replay_snapshot.exists()
    with caplog.at_level(logging.INFO, "scenaug"):
        resumed = serial(tmp_path, 2 * N, True, "replay.persist=false")
    (line,) = replay_warnings(caplog)
    assert "replay.persist is false" in line and "EMPTY replay" in line
    assert len(resumed.replay) == 0


def test_a_multi_seed_resume_restores_every_members_replay(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cfg = tiny(tmp_path, f"train.steps={N}")
    paths = paths_of(cfg).ensure()
    first = MultiSeedTrainer(cfg, paths, [0, 1], out=io.StringIO())
    assert first.run() == Status.SUCCESS
    with caplog.at_level(logging.INFO, "scenaug"):
        resumed = MultiSeedTrainer(tiny(tmp_path, f"train.steps={2 * N}"), paths, [0, 1], True, out=io.StringIO())
    assert replay_warnings(caplog) == []
    for k in range(2):
        assert resumed.replay.size(k) == first.replay.size(k) == N
        assert state_equal(resumed.replay.member_state_dict(k), first.replay.member_state_dict(k))
    assert f"resumed 2 members at {N} env steps, {N}/{N} transitions in their replays" in caplog.text
    paths.replay_snapshot.unlink()
    paths.replay_snapshot.with_name("checkpoint.replay.prev.pt").unlink(missing_ok=True)
    caplog.clear()
    with caplog.at_level(logging.INFO, "scenaug"):
        empty = MultiSeedTrainer(tiny(tmp_path, f"train.steps={2 * N}"), paths, [0, 1], True, out=io.StringIO())
    (line,) = replay_warnings(caplog)
    assert "EMPTY replay" in line and empty.replay.size(0) == empty.replay.size(1) == 0
