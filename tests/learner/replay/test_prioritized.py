"""Prioritized replay: the sum tree, sampling frequencies ∝ priority, IS weights,
β annealing, new rows at the top priority, the ring's wrap, and a state round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import DDPGConfig
from scenaug.common.errors import CheckpointError
from scenaug.learner.replay.prioritized import PrioritizedReplay, SumTree
from scenaug.learner.replay.uniform import ReplayBuffer

CFG = DDPGConfig()


def filled(n: int, capacity: int | None = None, seed: int = 0, cfg: DDPGConfig = CFG) -> PrioritizedReplay:
    """A replay of n transitions whose reward column is the row index."""
    replay = PrioritizedReplay(3, 2, capacity or n, seed, cfg)
    replay.add_batch(np.zeros((n, 3)), np.zeros((n, 2)), np.arange(n), np.zeros((n, 3)), np.zeros(n))
    return replay


def test_sum_tree_finds_the_leaf_of_each_prefix_sum() -> None:
    rng = np.random.default_rng(0)
    values = rng.uniform(0.0, 1.0, 37)
    values[[3, 20]] = 0.0  # zero-priority leaves are never found
    tree = SumTree(37)
    tree.set(np.arange(37), values)
    assert tree.total == pytest.approx(values.sum())
    mass = rng.uniform(0.0, values.sum(), 5000)
    want = np.searchsorted(np.cumsum(values), mass, side="right")
    np.testing.assert_array_equal(tree.find(mass), want)
    tree.set(np.array([5, 5]), [0.0, 2.0])  # repeated rows: the last value wins, sums stay exact
    assert tree.total == pytest.approx(values.sum() - values[5] + 2.0)


def test_sampling_frequencies_follow_priorities() -> None:
    replay = filled(6)
    errors = np.array([0.0, 0.05, 0.1, 0.3, 0.6, 2.0])
    replay.update_priorities(np.arange(6), errors)
    p = np.minimum(errors + CFG.per_epsilon, 1.0) ** CFG.per_alpha
    counts = np.zeros(6)
    for _ in range(1000):
        batch = replay.sample(32)
        assert batch.rows is not None
        np.testing.assert_array_equal(batch.rew.numpy(), batch.rows)  # rows name the transitions drawn
        counts += np.bincount(batch.rows, minlength=6)
    np.testing.assert_allclose(counts / counts.sum(), p / p.sum(), atol=0.01)


def test_importance_weights_and_beta_annealing() -> None:
    cfg = DDPGConfig(per_beta=0.4, per_beta_increment=0.1)
    replay = filled(4, cfg=cfg)
    replay.update_priorities(np.arange(4), np.array([0.0, 0.2, 0.5, 1.5]))
    p = np.minimum(np.array([0.0, 0.2, 0.5, 1.5]) + cfg.per_epsilon, 1.0) ** cfg.per_alpha
    for beta in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.0):
        batch = replay.sample(64)
        assert replay.beta == pytest.approx(beta)
        assert batch.weight is not None and batch.rows is not None
        want = (p[batch.rows] / p.min()) ** -beta
        np.testing.assert_allclose(batch.weight.numpy(), want, rtol=1e-6)
    assert batch.weight.max() == pytest.approx(1.0) and batch.weight.dtype == torch.float32


def test_new_transitions_enter_at_the_top_priority_and_the_ring_wraps() -> None:
    replay = filled(3, capacity=5)
    replay.update_priorities(np.arange(3), np.array([0.1, 0.3, 0.2]))
    top = replay.priority_of(0.3)
    replay.add_batch(np.zeros((4, 3)), np.zeros((4, 2)), np.arange(3, 7), np.zeros((4, 3)), np.zeros(4))
    # rows 3, 4 then 0, 1 (overwritten): all at the top priority; row 2 keeps its own
    prio = replay.state_dict()["priorities"]
    np.testing.assert_allclose(prio, [top, top, replay.priority_of(0.2), top, top])
    assert len(replay) == 5


def test_state_round_trip_continues_the_same_samples() -> None:
    a = filled(50, capacity=64, seed=3)
    for _ in range(5):
        batch = a.sample(8)
        assert batch.rows is not None
        a.update_priorities(batch.rows, np.random.default_rng(int(batch.rows[0])).uniform(0, 2, 8))
    b = PrioritizedReplay(3, 2, 64, seed=99, cfg=CFG)
    b.load_state_dict(a.state_dict())
    for _ in range(5):
        ba, bb = a.sample(8), b.sample(8)
        assert ba.rows is not None and bb.rows is not None and ba.weight is not None and bb.weight is not None
        np.testing.assert_array_equal(ba.rows, bb.rows)
        assert torch.equal(ba.weight, bb.weight)
        a.update_priorities(ba.rows, np.ones(8))
        b.update_priorities(bb.rows, np.ones(8))
    assert a.beta == b.beta


def test_a_uniform_replay_state_is_refused() -> None:
    uniform = ReplayBuffer(3, 2, 8, seed=0)
    uniform.add_batch(np.zeros((2, 3)), np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(CheckpointError, match="priorities"):
        PrioritizedReplay(3, 2, 8, 0, CFG).load_state_dict(uniform.state_dict())


def test_update_rejects_rows_never_written() -> None:
    with pytest.raises(ValueError, match="rows"):
        filled(4, capacity=8).update_priorities(np.array([6]), np.array([0.5]))


def test_clear_forgets_the_priorities_too() -> None:
    replay = filled(6, capacity=8)
    replay.update_priorities(np.arange(6), np.array([0.0, 0.0, 0.0, 0.0, 0.0, 5.0]))
    replay.clear()
    assert len(replay) == 0
    replay.add_batch(np.zeros((2, 3)), np.zeros((2, 2)), np.array([7.0, 8.0]), np.zeros((2, 3)), np.zeros(2))
    rows = np.concatenate([np.asarray(replay.sample(16).rows) for _ in range(20)])
    assert set(rows.tolist()) == {0, 1} and 0.4 < float(np.mean(rows)) < 0.6  # old row 5's mass is gone
