"""Update schedule (learner/schedule.py)."""

from __future__ import annotations

import pytest

from scenaug.common.config.sections import ScheduleConfig
from scenaug.common.errors import CheckpointError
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
