"""K members' uniform replays in one float32 array with a member axis.

The multi-seed trainer (``scenaug train --seeds K``) runs K independent seeds
in one process, and its stacked learner updates all K at once from a batch
with a leading member axis. The replay matches: one table (K, capacity, width)
whose plane k holds member k's rows laid out as in :class:`ReplayBuffer`
(``[obs | act | rew | next_obs | done]``), and plane k *is* a ReplayBuffer's
storage (``ReplayBuffer(..., table=plane_k)``), so member k fills, samples,
clears and checkpoints exactly as its single run's buffer would::

    check_replay_memory(k, capacity, row_width(obs_dim, act_dim))   # ConfigError if it cannot fit
    replay = StackedReplay(k, obs_dim, act_dim, capacity, seeds=[derive_seed(S + m, "replay") for m in range(k)])
    replay.add_batch(m, obs, act, rew, next_obs, done)        # member m's N transitions
    batch = replay.sample(B)                                  # Batch: obs (K, B, D), act (K, B, 2), rew (K, B), ...
    state = replay.member_state_dict(m)                       # ReplayBuffer.state_dict() format
    replay.load_member_state_dict(m, state)

Member m's rows come from member m's own generator, seeded ``seeds[m]``:
``sample(B)[..][m]`` equals ``ReplayBuffer(obs_dim, act_dim, capacity,
seeds[m]).sample(B)`` after the same rows were added to it, B by B.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from scenaug.common.errors import ConfigError
from scenaug.learner.replay.uniform import Batch, ReplayBuffer, batch_of, row_width

GIB = float(1 << 30)
FLOAT32_BYTES = 4


def available_memory_bytes() -> int | None:
    """Memory the kernel can hand out without swapping: ``MemAvailable`` of /proc/meminfo,
    else the free physical pages (``sysconf``), else None (unknown: nothing is checked)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024  # reported in kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def replay_bytes(k: int, capacity: int, width: int) -> int:
    """Bytes of the stacked table: K × capacity × width float32."""
    return k * capacity * width * FLOAT32_BYTES


def check_replay_memory(k: int, capacity: int, width: int, available_bytes: int | None = None) -> int:
    """The table's size in bytes, after checking that it fits in ``available_bytes``
    (by default :func:`available_memory_bytes`; unknown: no check). Raises a one-line
    ConfigError naming K, ``replay.capacity``, both sizes and the capacity that fits."""
    need = replay_bytes(k, capacity, width)
    free = available_memory_bytes() if available_bytes is None else available_bytes
    if free is None or need <= free:
        return need
    fits = free // replay_bytes(k, 1, width)
    fits = fits - fits % 1000 if fits >= 1000 else fits  # a round figure
    advice = (f"lower it with --set replay.capacity={fits} (fits) or train fewer seeds"
              if fits > 0 else "train fewer seeds")  # fmt: skip
    raise ConfigError(
        f"replay: {k} seeds x replay.capacity {capacity} x {width} float32 columns need "
        f"{need / GIB:.2f} GiB, more than the {free / GIB:.2f} GiB of memory available; {advice}"
    )


class StackedReplay:
    """K uniform replay buffers sharing one (K, capacity, width) float32 table; see the module docstring."""

    def __init__(
        self,
        k: int,
        obs_dim: int,
        act_dim: int,
        capacity: int,
        seeds: Sequence[int],
        available_bytes: int | None = None,
    ) -> None:
        if k <= 0:
            raise ValueError(f"stacked replay: k must be > 0, got {k}")
        if len(seeds) != k:
            raise ValueError(f"stacked replay: {len(seeds)} seeds for {k} members")
        if obs_dim <= 0 or act_dim <= 0 or capacity <= 0:
            raise ValueError("obs_dim, act_dim and capacity must be > 0")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.width = row_width(obs_dim, act_dim)
        check_replay_memory(k, capacity, self.width, available_bytes)
        self._table = np.zeros((k, capacity, self.width), dtype=np.float32)  # lazy: pages fill as rows do
        self.members = [
            ReplayBuffer(obs_dim, act_dim, capacity, int(seed), table=self._table[m]) for m, seed in enumerate(seeds)
        ]
        """Member m's buffer, writing into plane m of the table."""

    @property
    def k(self) -> int:
        return len(self.members)

    def size(self, member: int) -> int:
        """Transitions member ``member`` holds."""
        return len(self._member(member))

    def __len__(self) -> int:
        """The fewest transitions any member holds (what every member can sample from)."""
        return min(len(m) for m in self.members)

    def _member(self, member: int) -> ReplayBuffer:
        if not 0 <= member < len(self.members):
            raise IndexError(f"stacked replay: member {member}, there are {len(self.members)}")
        return self.members[member]

    def add_batch(self, member: int, obs: Any, act: Any, rew: Any, next_obs: Any, done: Any) -> None:
        """Store N transitions of member ``member`` (as :meth:`ReplayBuffer.add_batch`)."""
        self._member(member).add_batch(obs, act, rew, next_obs, done)

    def sample(self, batch_size: int, active: np.ndarray | None = None) -> Batch:
        """B rows of every member, member m's drawn by its own generator: one gather into
        (K, B, width), the Batch fields column views of it (obs (K, B, D), rew (K, B), ...).

        ``active`` (bool (K,), None: all) names the members that train on this sample: only
        they draw, so a member still in its warm-up keeps its stream exactly where its
        single run's is (its rows are row 0, which the learner leaves unused)."""
        if active is None:
            rows = np.stack([m.draw_rows(batch_size) for m in self.members])  # (K, B)
        else:
            rows = np.zeros((len(self.members), batch_size), dtype=np.int64)
            for m in np.flatnonzero(active):
                rows[m] = self.members[m].draw_rows(batch_size)
        members = np.arange(len(self.members))[:, None]
        return batch_of(torch.from_numpy(self._table[members, rows]), self.obs_dim, self.act_dim)

    def clear(self) -> None:
        """Forget every member's transitions (a stage switch with ``pretrain.keep_replay = false``);
        each member's sampling stream goes on, as :meth:`ReplayBuffer.clear` keeps it."""
        for m in self.members:
            m.clear()

    def update_priorities(self, rows: np.ndarray, priorities: np.ndarray) -> None:
        """Uniform replay keeps no priorities (as :meth:`ReplayBuffer.update_priorities`)."""

    def member_state_dict(self, member: int) -> dict[str, Any]:
        """Member ``member``'s state in :meth:`ReplayBuffer.state_dict` format (a single
        run's checkpoint can take it, and :meth:`load_member_state_dict` takes a single run's)."""
        return self._member(member).state_dict()

    def load_member_state_dict(self, member: int, state: dict[str, Any]) -> None:
        self._member(member).load_state_dict(state)
