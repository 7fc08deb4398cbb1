"""Uniform replay: a preallocated numpy ring buffer of imagined transitions.

Each transition is one float32 row ``[obs | act | rew | next_obs | done]`` of a
single (capacity, width) table, so ``sample`` is one fancy-index gather and one
zero-copy ``torch.from_numpy``; the Batch fields are column views of it.
``np.zeros`` is lazy, so the 5e5 default costs memory only as it fills.

    >>> buf = ReplayBuffer(obs_dim=4, act_dim=2, capacity=8, seed=0)
    >>> buf.add(np.zeros(4), np.zeros(2), 1.0, np.ones(4), False)
    >>> batch = buf.sample(3)
    >>> tuple(batch.obs.shape), float(batch.rew[0])
    ((3, 4), 1.0)

``done`` means terminal (reach or crash) only: a timeout is stored with
done = 0 so that the update bootstraps from V(s').

The buffer does not validate values: what reaches it was validated where it
was received (the codec and :mod:`~scenaug.learner.fleet.ingest`), or comes straight
from the serial trainer's own env. It keeps only the shape checks that stop a
caller's bug from misaligning rows.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.algorithms.interface import Batch
from scenaug.common.errors import CheckpointError, ScenaugError


class TransitionError(ScenaugError):
    """A transition batch whose columns do not fit this buffer's rows (a caller's bug)."""


def _rng_state_array(rng: np.random.Generator) -> np.ndarray:
    """PCG64 state as six int64 words (128-bit state and increment split in
    halves, plus the cached 32-bit draw), storable as a plain tensor."""
    st = rng.bit_generator.state
    if st["bit_generator"] != "PCG64":  # pragma: no cover - we construct PCG64 only
        raise CheckpointError(f"replay RNG {st['bit_generator']} cannot be saved")
    mask = (1 << 64) - 1
    s, inc = st["state"]["state"], st["state"]["inc"]
    words = [s >> 64, s & mask, inc >> 64, inc & mask, st["has_uint32"], st["uinteger"]]
    return np.array(words, dtype=np.uint64).view(np.int64)


def _rng_from_array(words: np.ndarray) -> np.random.Generator:
    w = [int(x) for x in np.asarray(words, dtype=np.int64).view(np.uint64)]
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = {
        "bit_generator": "PCG64",
        "state": {"state": (w[0] << 64) | w[1], "inc": (w[2] << 64) | w[3]},
        "has_uint32": w[4],
        "uinteger": w[5],
    }
    return rng


def row_width(obs_dim: int, act_dim: int) -> int:
    """Floats in one stored row ``[obs | act | rew | next_obs | done]``."""
    return 2 * obs_dim + act_dim + 2


RowSlices = tuple[slice, slice, int, slice, int]
"""Where obs, act, rew, next_obs and done sit in a replay row."""


def row_slices(obs_dim: int, act_dim: int) -> RowSlices:
    """The one layout of a replay row ``[obs | act | rew | next_obs | done]`` (of
    :func:`row_width`): the buffer's table, :func:`batch_of` and the replay log's records share it."""
    o, a = obs_dim, act_dim
    return slice(0, o), slice(o, o + a), o + a, slice(o + a + 1, 2 * o + a + 1), 2 * o + a + 1


def row_checks(obs_dim: int, act_dim: int) -> Callable[[npt.NDArray[np.float32]], list[tuple[npt.NDArray[np.bool_], str]]]:
    """The rules ingest applies to a batch (``TransitionBatch``, common/wire/messages.py),
    row by row on stored rows: every value finite, actions in [-1, 1], done 0 or 1. The
    replay log applies them to what it reads back, so that a row ingest would refuse never
    reaches the replay from disk either."""
    _, act, _, _, done = row_slices(obs_dim, act_dim)

    def check(rows: npt.NDArray[np.float32]) -> list[tuple[npt.NDArray[np.bool_], str]]:
        with np.errstate(invalid="ignore"):
            return [
                (np.asarray(~np.isfinite(rows).all(axis=1)), "a NaN or infinite value"),
                (np.asarray((np.abs(rows[:, act]) > 1.0).any(axis=1)), "an action outside [-1, 1]"),
                ((rows[:, done] != 0.0) & (rows[:, done] != 1.0), "done neither 0 nor 1"),
            ]

    return check


def pack_rows(
    obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, done: np.ndarray
) -> npt.NDArray[np.float32]:
    """N transitions as N float32 replay rows (the layout of :func:`row_slices`)."""
    cols = [obs, act, np.asarray(rew)[:, None], next_obs, np.asarray(done)[:, None]]
    return np.concatenate([np.asarray(c, dtype=np.float32) for c in cols], axis=1)


def batch_of(rows: torch.Tensor, obs_dim: int, act_dim: int) -> Batch:
    """The Batch whose fields are column views of gathered rows (..., width): one
    minibatch (B, width), or one per member (K, B, width) with a leading member axis."""
    obs, act, rew, next_obs, done = row_slices(obs_dim, act_dim)
    return Batch(rows[..., obs], rows[..., act], rows[..., rew], rows[..., next_obs], rows[..., done])


class ReplayBuffer:
    """Ring buffer with uniform, seeded sampling.

    Call sequence: ``add`` / ``add_batch`` as transitions arrive, ``sample(B)``
    per update, ``state_dict()`` into a checkpoint, ``load_state_dict`` on resume.

    ``table`` lends the rows' storage, a (capacity, width) float32 array the
    buffer writes into: one member's plane of a
    :class:`~scenaug.learner.stacked.replay.StackedReplay`. By default the
    buffer allocates its own.
    """

    def __init__(
        self, obs_dim: int, act_dim: int, capacity: int = 500_000, seed: int = 0, table: np.ndarray | None = None
    ) -> None:
        if obs_dim <= 0 or act_dim <= 0 or capacity <= 0:
            raise ValueError("obs_dim, act_dim and capacity must be > 0")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self._cols = row_slices(obs_dim, act_dim)
        self.width = row_width(obs_dim, act_dim)
        if table is None:
            table = np.zeros((capacity, self.width), dtype=np.float32)
        elif table.shape != (capacity, self.width) or table.dtype != np.float32:
            raise ValueError(
                f"replay table: shape {table.shape}, dtype {table.dtype}; expected ({capacity}, {self.width}) float32"
            )
        self._table = table
        self._ptr = 0
        self._size = 0
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self._size

    def add(
        self,
        obs: npt.ArrayLike,
        act: npt.ArrayLike,
        rew: float,
        next_obs: npt.ArrayLike,
        done: bool,
    ) -> None:
        """Store one transition (see ``add_batch``)."""
        self.add_batch(
            np.asarray(obs)[None], np.asarray(act)[None], np.asarray([rew]), np.asarray(next_obs)[None], np.asarray([done])
        )

    def add_batch(
        self,
        obs: npt.ArrayLike,
        act: npt.ArrayLike,
        rew: npt.ArrayLike,
        next_obs: npt.ArrayLike,
        done: npt.ArrayLike,
    ) -> None:
        """Store N transitions at once, wrapping around the ring; the oldest are
        overwritten when full. Values are trusted (validated upstream); a shape
        that does not fit the rows raises TransitionError before anything is written."""
        o = np.asarray(obs, dtype=np.float32)
        n = o.shape[0] if o.ndim == 2 else -1
        fields: dict[str, tuple[np.ndarray, tuple[int, ...] | None]] = {
            "obs": (o, (n, self.obs_dim)),
            "act": (np.asarray(act, dtype=np.float32), (n, self.act_dim)),
            "rew": (np.asarray(rew, dtype=np.float32), (n,)),
            "next_obs": (np.asarray(next_obs, dtype=np.float32), (n, self.obs_dim)),
            "done": (np.asarray(done, dtype=np.float32), (n,)),
        }
        for name, (arr, shape) in fields.items():
            if n < 0 or arr.shape != shape:
                want = "(N, %d)" % self.obs_dim if n < 0 else str(shape)
                raise TransitionError(f"transition batch: {name} has shape {arr.shape}, expected {want}")
        if n == 0:
            return
        if n > self.capacity:  # only the newest `capacity` rows survive anyway
            fields = {k: (v[0][-self.capacity :], None) for k, v in fields.items()}
            n = self.capacity
        rows = (self._ptr + np.arange(n)) % self.capacity
        c_obs, c_act, c_rew, c_next, c_done = self._cols
        t = self._table
        t[rows, c_obs] = fields["obs"][0]
        t[rows, c_act] = fields["act"][0]
        t[rows, c_rew] = fields["rew"][0]
        t[rows, c_next] = fields["next_obs"][0]
        t[rows, c_done] = fields["done"][0]
        self._ptr = int((self._ptr + n) % self.capacity)
        self._size = min(self._size + n, self.capacity)

    def draw_rows(self, batch_size: int) -> npt.NDArray[np.int64]:
        """The rows ``sample(batch_size)`` gathers: uniform with replacement over the stored ones."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return self._rng.integers(0, self._size, size=batch_size)

    def sample(self, batch_size: int) -> Batch:
        """Uniform sample with replacement of ``batch_size`` stored transitions."""
        rows = torch.from_numpy(self._table[self.draw_rows(batch_size)])
        return batch_of(rows, self.obs_dim, self.act_dim)

    def clear(self) -> None:
        """Forget every stored transition (a stage switch with ``pretrain.keep_replay = false``).

        The sampling RNG is not reset: it stays one stream over the whole run, and
        its state is in :meth:`state_dict`, so a resumed run still samples bit for bit."""
        self._ptr = 0
        self._size = 0

    def update_priorities(self, rows: np.ndarray, priorities: np.ndarray) -> None:
        """Uniform replay keeps no priorities (its samples carry no rows, so the
        training loop never calls this)."""

    def state_dict(self) -> dict[str, Any]:
        """Plain arrays and ints: the filled rows, write position and RNG state."""
        return {
            "table": self._table[: self._size].copy(),
            "ptr": self._ptr,
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "rng": _rng_state_array(self._rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict()`` output (numpy arrays or CPU tensors)."""
        for key in ("capacity", "obs_dim", "act_dim"):
            if int(state[key]) != getattr(self, key):
                raise CheckpointError(f"replay: checkpoint {key} = {int(state[key])}, this buffer has {getattr(self, key)}")
        table = np.asarray(state["table"], dtype=np.float32)
        if table.ndim != 2 or table.shape[1] != self.width or table.shape[0] > self.capacity:
            raise CheckpointError(f"replay: table has shape {table.shape}, expected (<= {self.capacity}, {self.width})")
        self._table[: table.shape[0]] = table
        self._size = table.shape[0]
        self._ptr = int(state["ptr"]) % self.capacity
        self._rng = _rng_from_array(np.asarray(state["rng"]))
