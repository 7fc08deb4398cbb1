"""Proportional prioritized replay (Schaul et al. 2016) as DDPG_SG's code uses it.

Row i holds priority p_i; a sample of B rows draws one value per stratum of
the priority mass and walks a sum tree down to its leaf:

    P = Σ_i p_i,   v_b ~ U[b P / B, (b + 1) P / B),   b = 0 … B-1
    row_b = the leaf whose prefix-sum interval holds v_b      (so P(i) = p_i / P)
    w_b   = (P(row_b) / min_i P(i)) ^ (-β) = (p_row_b / min_i p_i) ^ (-β)
    β     ← min(1, β + Δβ)            before every sample (Xie's Memory.sample)

After the update, the rows get p_i = min(|δ_i| + ε, 1) ^ α from the new TD
errors δ; a new transition enters at the largest stored priority (1 when
empty), so it is replayed at least once soon. Defaults (``[ddpg]``):
α = 0.6, β = 0.4, Δβ = 0.001, ε = 0.01, as in Xie's ``PrioritizedBuffer.py``.
One difference: the minimum for the IS weights runs over filled rows only
(Xie's runs over every leaf, empty ones included, which is 0 until the buffer
is full; the code only samples after it is).

The tree is an array of 2L nodes over L = the next power of two ≥ capacity
leaves (node n has children 2n and 2n+1; leaves at L … 2L-1), and every
operation is vectorised over the batch: a descent is log2 L numpy steps
for all B values at once, an update re-sums the touched parents level by
level (exact sums, no drift from adding differences).

    replay = PrioritizedReplay(obs_dim, act_dim, capacity, seed, cfg.ddpg)
    replay.add_batch(obs, act, rew, next_obs, done)
    batch = replay.sample(32)                              # batch.weight, batch.rows
    replay.update_priorities(batch.rows, abs_td_errors)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.config.sections import DDPGConfig
from scenaug.common.errors import CheckpointError
from scenaug.learner.replay.uniform import Batch, ReplayBuffer

MAX_PRIORITY = 1.0
"""Priorities are min(|δ| + ε, 1) ^ α ≤ 1 (Xie's abs_err_upper)."""


class SumTree:
    """Leaf values and their prefix-sum tree over a power-of-two number of leaves."""

    def __init__(self, capacity: int) -> None:
        self.leaves = 1 << max(0, int(capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.leaves)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def values(self, rows: npt.NDArray[np.int64]) -> np.ndarray:
        return self.tree[self.leaves + rows]

    def set(self, rows: npt.NDArray[np.int64], values: npt.ArrayLike) -> None:
        """Set leaves (the last value wins for a repeated row) and re-sum their ancestors."""
        nodes = self.leaves + np.asarray(rows, dtype=np.int64)
        self.tree[nodes] = values
        nodes = np.unique(nodes // 2)
        while nodes[0] >= 1:
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]
            if nodes[0] == 1:
                break
            nodes = np.unique(nodes // 2)

    def find(self, mass: np.ndarray) -> npt.NDArray[np.int64]:
        """The leaf (row) whose prefix-sum interval holds each value of ``mass``, all at once."""
        node = np.ones(mass.shape, dtype=np.int64)
        v = mass.astype(np.float64).copy()
        while node[0] < self.leaves:
            left = self.tree[2 * node]
            right = v >= left
            v = np.where(right, v - left, v)
            node = 2 * node + right
        return node - self.leaves


class PrioritizedReplay(ReplayBuffer):
    """The ring buffer of :class:`ReplayBuffer` with proportional priorities (module docstring)."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, seed: int, cfg: DDPGConfig) -> None:
        super().__init__(obs_dim, act_dim, capacity, seed)
        self.cfg = cfg
        self.beta = cfg.per_beta
        self._tree = SumTree(capacity)

    def add_batch(
        self, obs: npt.ArrayLike, act: npt.ArrayLike, rew: npt.ArrayLike, next_obs: npt.ArrayLike, done: npt.ArrayLike
    ) -> None:
        """Store N transitions at the largest stored priority (1 when empty)."""
        ptr, before = self._ptr, self._size
        super().add_batch(obs, act, rew, next_obs, done)
        written = min(int(np.asarray(rew).reshape(-1).shape[0]), self.capacity)
        if written == 0:
            return
        top = float(self._tree.values(np.arange(before)).max()) if before else MAX_PRIORITY
        self._tree.set((ptr + np.arange(written)) % self.capacity, top if top > 0 else MAX_PRIORITY)

    def clear(self) -> None:
        """Forget every transition and its priority; β keeps its schedule (it counts samples)."""
        super().clear()
        self._tree = SumTree(self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """B stratified draws ∝ priority, with IS weights normalised by the largest (β grows first)."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        self.beta = min(1.0, self.beta + self.cfg.per_beta_increment)
        total = self._tree.total
        edges = np.arange(batch_size, dtype=np.float64) * (total / batch_size)
        mass = edges + self._rng.random(batch_size) * (total / batch_size)
        rows = np.minimum(self._tree.find(np.minimum(mass, np.nextafter(total, 0.0))), self._size - 1)
        p = self._tree.values(rows)
        p_min = float(self._tree.values(np.arange(self._size)).min())
        weight = np.power(p / p_min, -self.beta).astype(np.float32)
        table = torch.from_numpy(self._table[rows])
        c_obs, c_act, c_rew, c_next, c_done = self._cols
        return Batch(
            table[:, c_obs], table[:, c_act], table[:, c_rew], table[:, c_next], table[:, c_done],
            torch.from_numpy(weight), rows.astype(np.int64),
        )  # fmt: skip

    def priority_of(self, abs_td_error: npt.ArrayLike) -> np.ndarray:
        """p = min(|δ| + ε, 1) ^ α."""
        err = np.abs(np.asarray(abs_td_error, dtype=np.float64)) + self.cfg.per_epsilon
        return np.power(np.minimum(err, MAX_PRIORITY), self.cfg.per_alpha)

    def update_priorities(self, rows: np.ndarray, priorities: np.ndarray) -> None:
        """Give the sampled ``rows`` the priorities of their new |TD errors| (``priorities``)."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return
        if rows.min() < 0 or rows.max() >= max(self._size, 1):
            raise ValueError(f"priority rows must be in [0, {self._size}), got {rows.min()}..{rows.max()}")
        self._tree.set(rows, self.priority_of(priorities))

    def state_dict(self) -> dict[str, Any]:
        """The ring buffer's state plus the filled rows' priorities and β."""
        state = super().state_dict()
        state["priorities"] = self._tree.values(np.arange(self._size)).copy()
        state["beta"] = self.beta
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if "priorities" not in state:
            raise CheckpointError("replay: checkpoint has no priorities (saved by a uniform replay)")
        prio = np.asarray(state["priorities"], dtype=np.float64)
        if prio.shape != (self._size,):
            raise CheckpointError(f"replay: priorities have shape {prio.shape}, expected ({self._size},)")
        self._tree = SumTree(self.capacity)
        if self._size:
            self._tree.set(np.arange(self._size), prio)
        self.beta = float(state["beta"])
