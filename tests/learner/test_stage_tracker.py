"""StageTracker (learner/stage_change.py): the switch as one event, and the replay per pretrain.keep_replay."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from scenaug.common.config.sections import load_config
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.uniform import ReplayBuffer
from scenaug.learner.stage_change import StageTracker


def _filled(n: int) -> ReplayBuffer:
    buf = ReplayBuffer(obs_dim=4, act_dim=2, capacity=100, seed=0)
    rng = np.random.default_rng(0)
    buf.add_batch(rng.random((n, 4)), rng.random((n, 2)), rng.random(n), rng.random((n, 4)), np.zeros(n))
    return buf


@pytest.mark.parametrize("keep", [True, False])
def test_switch_once_at_the_boundary_and_replay_per_config(keep: bool, caplog: pytest.LogCaptureFixture) -> None:
    cfg = load_config("sac_pret", ["pretrain.steps=30", f"pretrain.keep_replay={str(keep).lower()}"])
    replay, limiter = _filled(30), RateLimiter(target_ratio=1.0, tolerance=10.0)
    limiter.start()
    tracker = StageTracker.for_config(cfg, 0, replay, on_clear=limiter.pause)
    with caplog.at_level(logging.INFO, "scenaug.stages"):
        assert tracker.advance(29, learner_step=5) is None and tracker.current.name == "pretrain"
        stage = tracker.advance(30, learner_step=6)
        assert stage is not None and (stage.index, stage.map) == (1, "env1")
        assert tracker.advance(31, learner_step=7) is None and tracker.advance(500, learner_step=8) is None
    assert tracker.switches == 1 and tracker.stats() == {"learner/stage": 1}
    [line] = [r.getMessage() for r in caplog.records]
    assert line.startswith("stage 2/2 (main, env1) at 30 env steps (6 updates): pretrain on env4 done")
    if keep:
        assert len(replay) == 30 and limiter.started and "replay kept (30 transitions)" in line
    else:
        assert len(replay) == 0 and not limiter.started  # training waits for replay.min_size again
        assert "replay emptied (30 transitions of env4 dropped" in line
        with pytest.raises(ValueError, match="empty"):
            replay.sample(4)


@pytest.mark.parametrize(("env_steps", "stage"), [(0, 0), (29, 0), (30, 1), (31, 1)])
def test_a_resumed_tracker_starts_in_the_stage_of_its_counters(env_steps: int, stage: int) -> None:
    cfg = load_config("sac_pret", ["pretrain.steps=30", "pretrain.keep_replay=false"])
    replay = _filled(10)
    tracker = StageTracker.for_config(cfg, env_steps, replay)
    assert tracker.current.index == stage
    assert tracker.advance(env_steps, learner_step=0) is None  # restoring is not a switch
    assert len(replay) == 10 and tracker.switches == 0


def test_a_one_stage_config_never_switches() -> None:
    tracker = StageTracker.for_config(load_config("sac_sr"), 0, _filled(5))
    assert all(tracker.advance(n, learner_step=0) is None for n in (0, 1, 10**7))
    assert tracker.stats() == {"learner/stage": 0}


def test_clear_empties_the_replay_and_it_refills() -> None:
    buf = _filled(20)
    buf.clear()
    assert len(buf) == 0
    buf.add_batch(np.ones((3, 4)), np.ones((3, 2)), np.ones(3), np.ones((3, 4)), np.zeros(3))
    assert len(buf) == 3 and float(buf.sample(8).obs.min()) == 1.0  # only the new rows are sampled
