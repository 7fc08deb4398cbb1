"""Update schedule (learner/schedule.py)."""

from __future__ import annotations

import pytest

from scenaug.common.config.sections import ScheduleConfig
from scenaug.common.errors import CheckpointError
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.schedule import UpdateSchedule


def test_episode_end_gives_t_updates_after_min_replay() -> None:
    sched = UpdateSchedule(ScheduleConfig(mode="episode_end"), min_replay=100)
    assert sum(sched.on_step(n) for n in range(150)) == 0
    assert sched.on_episode_end(episode_steps=80, replay_size=80) == 0  # below min_replay
    assert sched.on_episode_end(episode_steps=137, replay_size=217) == 137
    assert sched.updates_due == 137 and sched.episodes == 2


@pytest.mark.parametrize("ratio, steps, expected", [(1.0, 50, 50), (0.1, 1000, 100), (0.25, 9, 2), (3.0, 7, 21), (1 / 3, 3000, 1000)])
def test_ratio_accumulates_exactly(ratio: float, steps: int, expected: int) -> None:
    sched = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=ratio), min_replay=0)
    dues = [sched.on_step(replay_size=10_000) for _ in range(steps)]
    assert sum(dues) == expected
    assert sched.on_episode_end(200, 10_000) == 0


def test_ratio_point_one_is_periodic_forever() -> None:
    sched = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=0.1), min_replay=0)
    dues = [sched.on_step(1) for _ in range(100_000)]
    assert sum(dues) == 10_000
    assert [i for i, d in enumerate(dues[:40]) if d] == [9, 19, 29, 39]


def test_no_credit_before_min_replay() -> None:
    sched = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=0.5), min_replay=10)
    assert sum(sched.on_step(size) for size in range(10)) == 0
    assert [sched.on_step(10 + k) for k in range(4)] == [0, 1, 0, 1]


def test_state_round_trip_and_mode_check() -> None:
    cfg = ScheduleConfig(mode="ratio", updates_per_step=0.3)
    a = UpdateSchedule(cfg, 0)
    for _ in range(7):
        a.on_step(1)
    b = UpdateSchedule(cfg, 0)
    b.load_state_dict(a.state_dict())
    assert [a.on_step(1) for _ in range(20)] == [b.on_step(1) for _ in range(20)]
    assert a.state_dict() == b.state_dict()
    with pytest.raises(CheckpointError, match="mode"):
        UpdateSchedule(ScheduleConfig(), 0).load_state_dict(a.state_dict())


def test_on_insert_is_on_step_per_transition_then_on_episode_end_per_episode() -> None:
    """The loop's one call (learner/loop.py) hands out what the per-step calls did."""
    for mode in ("ratio", "episode_end"):
        cfg = ScheduleConfig(mode=mode, updates_per_step=0.3)  # type: ignore[arg-type]
        one, other = UpdateSchedule(cfg, min_replay=5), UpdateSchedule(cfg, min_replay=5)
        for size, (count, episodes) in enumerate([(4, []), (4, [7]), (3, [2, 9]), (8, [])], start=3):
            expected = sum(other.on_step(size) for _ in range(count)) + sum(other.on_episode_end(n, size) for n in episodes)
            assert one.on_insert(count, episodes, size) == expected
        assert one.state_dict() == other.state_dict()


def test_the_rate_limiter_owes_what_the_one_schedule_owes() -> None:
    """limiter.target_ratio is the ratio of UpdateSchedule.for_learner: exact fractions, so 3
    inserts at 0.1 owe 3/10 of an update, not the float 0.30000000000000004."""
    lim = RateLimiter(target_ratio=0.1, tolerance=10.0)
    lim.start()
    lim.record_inserts(3)
    assert lim.owed() == float(UpdateSchedule.for_learner(0.1).owed(3, 0)) == 0.3
