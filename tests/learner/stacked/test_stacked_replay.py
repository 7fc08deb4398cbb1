"""StackedReplay: member m samples, wraps, clears and checkpoints exactly as its own ReplayBuffer."""

from __future__ import annotations

import re

import numpy as np
import pytest

from scenaug.common.errors import CheckpointError, ConfigError
from scenaug.common.seeding import derive_seed
from scenaug.learner.replay.uniform import Batch, ReplayBuffer, row_width
from scenaug.learner.stacked.replay import StackedReplay, available_memory_bytes, check_replay_memory, replay_bytes

OBS, ACT, S = 6, 2, 3


def rows(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """n random transitions (obs, act, rew, next_obs, done)."""
    return (
        rng.normal(size=(n, OBS)), rng.uniform(-1, 1, (n, ACT)), rng.normal(size=n),
        rng.normal(size=(n, OBS)), rng.random(n) < 0.2,
    )  # fmt: skip


def member_part(batch: Batch, m: int) -> list[np.ndarray]:
    return [t[m].numpy() for t in batch.transitions]


def assert_same_batch(stacked: Batch, m: int, single: Batch) -> None:
    for got, want in zip(member_part(stacked, m), single.transitions, strict=True):
        np.testing.assert_array_equal(got, want.numpy())


def assert_same_state(got: dict[str, object], want: dict[str, object]) -> None:
    assert got.keys() == want.keys()
    for key in want:
        np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(want[key]), err_msg=key)


def filled(k: int, capacity: int, adds: int) -> tuple[StackedReplay, list[ReplayBuffer]]:
    """A stacked replay and K single buffers (the single runs' seeds) fed the same rows."""
    seeds = [derive_seed(S + m, "replay") for m in range(k)]
    stacked = StackedReplay(k, OBS, ACT, capacity, seeds)
    singles = [ReplayBuffer(OBS, ACT, capacity, seed) for seed in seeds]
    rng = np.random.default_rng(0)
    for step in range(adds):
        for m, single in enumerate(singles):
            batch = rows(rng, 1 + (step + m) % 3)  # members fill at their own pace
            stacked.add_batch(m, *batch)
            single.add_batch(*batch)
    return stacked, singles


def test_each_members_sample_is_its_own_buffers_sample_after_wrapping() -> None:
    stacked, singles = filled(k=3, capacity=40, adds=30)  # 45 to 60 rows each: every member wrapped
    assert [stacked.size(m) for m in range(3)] == [len(s) for s in singles] == [40, 40, 40]
    assert len(stacked) == 40 and stacked.k == 3
    for _ in range(5):
        batch = stacked.sample(16)
        assert batch.obs.shape == (3, 16, OBS) and batch.act.shape == (3, 16, ACT)
        assert batch.rew.shape == (3, 16) and batch.done.shape == (3, 16) and batch.next_obs.shape == (3, 16, OBS)
        for m, single in enumerate(singles):
            assert_same_batch(batch, m, single.sample(16))
    for m, single in enumerate(singles):
        assert_same_state(stacked.member_state_dict(m), single.state_dict())


def test_wrap_around_keeps_each_members_newest_rows_in_ring_order() -> None:
    stacked = StackedReplay(2, OBS, ACT, capacity=7, seeds=[1, 2])
    rng = np.random.default_rng(1)
    sent = [rows(rng, 10), rows(rng, 4)]
    for start in range(0, 10, 3):  # member 0: 10 rows in batches of 3 and 1
        stacked.add_batch(0, *(col[start : start + 3] for col in sent[0]))
    stacked.add_batch(1, *sent[1])
    state = stacked.member_state_dict(0)
    assert state["ptr"] == 3 and stacked.size(0) == 7 and stacked.size(1) == 4 and len(stacked) == 4
    ring = np.asarray(state["table"])
    newest = np.roll(np.arange(3, 10), 3)  # rows 7, 8, 9 overwrote slots 0, 1, 2
    np.testing.assert_array_equal(ring[:, :OBS], sent[0][0][newest].astype(np.float32))
    other = np.asarray(stacked.member_state_dict(1)["table"])
    np.testing.assert_array_equal(other[:, :OBS], sent[1][0].astype(np.float32))


def test_member_state_goes_into_and_out_of_a_single_runs_buffer() -> None:
    stacked, singles = filled(k=3, capacity=25, adds=12)
    stacked.sample(8)
    singles[1].sample(8)  # both generators moved on by one draw
    out = ReplayBuffer(OBS, ACT, 25, seed=999)
    out.load_state_dict(stacked.member_state_dict(1))  # a single run resumes member 1
    into = StackedReplay(3, OBS, ACT, 25, seeds=[7, 8, 9])
    into.load_member_state_dict(2, singles[1].state_dict())  # member 2 resumes a single run
    into.load_member_state_dict(0, stacked.member_state_dict(0))
    into.load_member_state_dict(1, stacked.member_state_dict(2))  # members need not keep their places
    assert_same_state(out.state_dict(), singles[1].state_dict())
    assert_same_state(into.member_state_dict(2), singles[1].state_dict())
    for _ in range(3):
        want = singles[1].sample(10)
        for got, expected in zip(out.sample(10).transitions, want.transitions, strict=True):
            np.testing.assert_array_equal(got.numpy(), expected.numpy())
        both = into.sample(10)
        assert_same_batch(both, 2, want)
        ref = stacked.sample(10)
        assert_same_batch(both, 0, Batch(*(t[0] for t in ref.transitions)))
        assert_same_batch(both, 1, Batch(*(t[2] for t in ref.transitions)))
    with pytest.raises(CheckpointError, match="capacity = 25, this buffer has 30"):
        StackedReplay(1, OBS, ACT, 30, [0]).load_member_state_dict(0, singles[0].state_dict())


def test_clear_empties_every_member_and_keeps_the_sampling_streams() -> None:
    stacked, singles = filled(k=2, capacity=30, adds=10)
    stacked.clear()
    for single in singles:
        single.clear()
    assert len(stacked) == 0 and [stacked.size(m) for m in range(2)] == [0, 0]
    with pytest.raises(ValueError, match="empty replay"):
        stacked.sample(4)
    rng = np.random.default_rng(5)
    for m, single in enumerate(singles):
        batch = rows(rng, 6)
        stacked.add_batch(m, *batch)
        single.add_batch(*batch)
    batch = stacked.sample(9)
    for m, single in enumerate(singles):
        assert_same_batch(batch, m, single.sample(9))


def test_a_replay_that_cannot_fit_is_refused_with_the_capacity_that_would() -> None:
    width = row_width(34, 2)
    free = 3 * (1 << 30)
    assert check_replay_memory(5, 1000, width, available_bytes=free) == replay_bytes(5, 1000, width)
    with pytest.raises(ConfigError) as err:
        check_replay_memory(5, 3_000_000, width, available_bytes=free)
    line = str(err.value)
    assert "\n" not in line
    assert "5 seeds x replay.capacity 3000000" in line
    assert f"{replay_bytes(5, 3_000_000, width) / (1 << 30):.2f} GiB" in line and "3.00 GiB" in line
    match = re.search(r"--set replay\.capacity=(\d+) \(fits\)", line)
    assert match is not None
    n = int(match.group(1))
    assert replay_bytes(5, n, width) <= free < replay_bytes(5, n + 1000, width)
    with pytest.raises(ConfigError, match="train fewer seeds$"):
        check_replay_memory(5, 10, width, available_bytes=100)  # not even one row each fits
    with pytest.raises(ConfigError, match="2 seeds x replay.capacity 100000"):
        StackedReplay(2, 34, 2, 100_000, [0, 1], available_bytes=1 << 20)  # refused before allocating


def test_available_memory_is_read_from_this_machine() -> None:
    free = available_memory_bytes()
    assert free is not None and free > 0  # /proc/meminfo here; sysconf where there is none
    assert check_replay_memory(2, 10, row_width(34, 2)) == replay_bytes(2, 10, row_width(34, 2))  # the real figure
