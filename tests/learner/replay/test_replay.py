"""Replay ring buffer (learner/replay/uniform.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenaug.common.errors import CheckpointError
from scenaug.learner.replay.uniform import Batch, ReplayBuffer, TransitionError


def _rows(n: int, start: int = 0, obs_dim: int = 3) -> tuple[np.ndarray, ...]:
    ids = np.arange(start, start + n, dtype=np.float32)
    obs = np.repeat(ids[:, None], obs_dim, 1)
    return obs, np.stack([ids, -ids], 1), ids * 10, obs + 0.5, (ids % 2 == 0).astype(np.float32)


def test_add_batch_wraps_around_and_keeps_rows_aligned() -> None:
    buf = ReplayBuffer(obs_dim=3, act_dim=2, capacity=10, seed=0)
    buf.add_batch(*_rows(7))
    buf.add_batch(*_rows(6, start=7))  # wraps: rows 0..2 now hold ids 10..12
    assert len(buf) == 10
    batch = buf.sample(500)
    assert isinstance(batch, Batch) and batch.obs.dtype == torch.float32
    ids = batch.obs[:, 0]
    assert set(ids.tolist()) == set(range(3, 13))  # the 3 oldest were overwritten
    torch.testing.assert_close(batch.act[:, 1], -ids)
    torch.testing.assert_close(batch.rew, ids * 10)
    torch.testing.assert_close(batch.next_obs, batch.obs + 0.5)
    torch.testing.assert_close(batch.done, (ids % 2 == 0).float())


def test_single_add_and_oversized_batch() -> None:
    buf = ReplayBuffer(3, 2, capacity=4, seed=0)
    buf.add(np.zeros(3), np.zeros(2), 1.0, np.ones(3), True)
    assert len(buf) == 1 and buf.sample(1).done.item() == 1.0
    buf.add_batch(*_rows(9))  # more than capacity: the newest 4 survive
    assert len(buf) == 4
    assert set(buf.sample(200).obs[:, 0].tolist()) == {5.0, 6.0, 7.0, 8.0}


def test_sampling_is_seeded_and_uniform() -> None:
    a, b = ReplayBuffer(3, 2, 100, seed=5), ReplayBuffer(3, 2, 100, seed=5)
    for buf in (a, b):
        buf.add_batch(*_rows(100))
    torch.testing.assert_close(a.sample(64).obs, b.sample(64).obs)
    counts = np.bincount(a.sample(100_000).obs[:, 0].numpy().astype(int), minlength=100)
    assert counts.min() > 850 and counts.max() < 1150  # mean 1000, sd ~31


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("obs", np.zeros((4, 5)), "obs has shape"),
        ("act", np.zeros((3, 2)), "act has shape"),
        ("rew", np.zeros((4, 1)), "rew has shape"),
        ("done", np.zeros(5), "done has shape"),
    ],
)
def test_add_batch_checks_shapes_before_writing(field: str, value: np.ndarray, match: str) -> None:
    """Shapes are the buffer's own invariant (rows must stay aligned); values were
    validated where they were received (tests/common, tests/learner/fleet/test_ingest.py)."""
    buf = ReplayBuffer(3, 2, 10, seed=0)
    fields = dict(zip(("obs", "act", "rew", "next_obs", "done"), _rows(4)))
    fields[field] = value
    with pytest.raises(TransitionError, match=match):
        buf.add_batch(**fields)
    assert len(buf) == 0


def test_bool_terminals_from_the_env_store_as_done() -> None:
    """The serial trainer feeds env columns directly: bool terminals become 1.0 / 0.0."""
    buf = ReplayBuffer(3, 2, 10, seed=0)
    obs, act, rew, nxt, _ = _rows(4)
    buf.add_batch(obs, act, rew, nxt, np.array([True, False, False, True]))
    batch = buf.sample(200)
    torch.testing.assert_close(batch.done, (batch.obs[:, 0] % 3 == 0).float())


def test_state_round_trip_continues_identically() -> None:
    buf = ReplayBuffer(3, 2, 10, seed=1)
    buf.add_batch(*_rows(13))
    buf.sample(7)  # advance the RNG
    other = ReplayBuffer(3, 2, 10, seed=99)
    state = buf.state_dict()
    assert all(isinstance(v, (np.ndarray, int)) for v in state.values())
    other.load_state_dict({k: torch.as_tensor(v) if isinstance(v, np.ndarray) else v for k, v in state.items()})
    assert len(other) == len(buf)
    for _ in range(3):
        torch.testing.assert_close(other.sample(16).obs, buf.sample(16).obs)
    buf.add_batch(*_rows(2, start=50))
    other.add_batch(*_rows(2, start=50))
    torch.testing.assert_close(other.sample(64).obs, buf.sample(64).obs)


def test_load_rejects_other_shapes() -> None:
    state = ReplayBuffer(3, 2, 10, seed=0).state_dict()
    with pytest.raises(CheckpointError, match="obs_dim"):
        ReplayBuffer(4, 2, 10, seed=0).load_state_dict(state)


def test_empty_sample_raises() -> None:
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2, 10).sample(1)
