"""The transition columns: the one declaration of what a transition is, on both sides.

An actor's rollout produces :class:`TransitionColumns` (N rows of the 11
columns, each in its wire dtype); a
:class:`~scenaug.common.wire.messages.TransitionBatch` *is* these columns plus
a header (it inherits the fields, so the wire keeps one msgpack key per
column); the learner's ingest reads them back. :data:`COLUMNS` says, once, each
column's wire dtype, whether it must be finite and its shape, and both the
message's validation and the codec's dtype tables are derived from it::

    cols = TransitionColumns.of(observation=obs, action=act, ...)  # cast, no checks
    head, tail = cols.split(256)
    TransitionColumns.concat([head, tail]).count == cols.count

Constructing columns never validates: a sender's own arrays are trusted, and
a transition is validated once, where it is received (the codec).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

F32 = np.dtype("<f4")
I32 = np.dtype("<i4")
I64 = np.dtype("<i8")
BOOL = np.dtype("|b1")
FloatArray = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
Int32Array = npt.NDArray[np.int32]
BoolArray = npt.NDArray[np.bool_]

ACTION_DIM = 2
"""An action is (v, ω) in [-1, 1]² (``augment.action_to_velocity``): the width of the
"act" column, of every replay's action and of the policy's output."""


class ColumnSpec(NamedTuple):
    """How one column travels and what a receiver requires of it."""

    dtype: np.dtype[Any]
    finite: bool
    """True: a NaN or an infinity makes the whole batch a rejection."""
    width: Literal["", "obs", "act"]
    """"": shape (N,); "obs": (N, obs_dim); "act": (N, act_dim)."""


@dataclass(frozen=True, kw_only=True)
class TransitionColumns:
    """N transitions (s_i, a_i, r_i, s'_i, d_i) with their bookkeeping, as column arrays.

    ``terminal`` is true for reach and crash only (a timeout is ``truncated``
    and bootstraps); ``policy_version`` is the version that chose ``action``
    (-1: the PID guide drove); ``step`` is the index within the episode."""

    episode_id: IntArray
    step: Int32Array
    rho: FloatArray
    policy_version: IntArray
    observation: FloatArray
    action: FloatArray
    reward: FloatArray
    next_observation: FloatArray
    terminal: BoolArray
    truncated: BoolArray
    controller: Int32Array
    """Which :class:`~scenaug.common.wire.vocabulary.Controller` chose ``action``."""

    @classmethod
    def of(cls, **arrays: npt.ArrayLike) -> TransitionColumns:
        """Columns from array-likes, each cast to its wire dtype (a no-op when it has it)."""
        return cls(**{name: np.ascontiguousarray(arrays[name], dtype=spec.dtype) for name, spec in COLUMNS.items()})

    @property
    def count(self) -> int:
        """N, the number of transitions (rows)."""
        return int(self.reward.shape[0])

    def column_dict(self) -> dict[str, np.ndarray]:
        """The 11 columns by name (views, no copy)."""
        return {name: getattr(self, name) for name in COLUMNS}

    def columns(self) -> TransitionColumns:
        """Just the columns (views): of a TransitionBatch, without its header."""
        return TransitionColumns(**self.column_dict())

    def split(self, n: int) -> tuple[TransitionColumns, TransitionColumns]:
        """The first ``n`` rows and the rest, as views."""
        cols = self.column_dict()
        head = TransitionColumns(**{k: v[:n] for k, v in cols.items()})
        tail = TransitionColumns(**{k: v[n:] for k, v in cols.items()})
        return head, tail

    @staticmethod
    def concat(parts: list[TransitionColumns]) -> TransitionColumns:
        """One set of columns holding ``parts`` in order (a single part is returned as is)."""
        if len(parts) == 1:
            return parts[0]
        return TransitionColumns(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in COLUMNS})


COLUMNS: dict[str, ColumnSpec] = {
    "episode_id": ColumnSpec(I64, False, ""),
    "step": ColumnSpec(I32, False, ""),
    "rho": ColumnSpec(F32, True, ""),
    "policy_version": ColumnSpec(I64, False, ""),
    "observation": ColumnSpec(F32, True, "obs"),
    "action": ColumnSpec(F32, True, "act"),
    "reward": ColumnSpec(F32, True, ""),
    "next_observation": ColumnSpec(F32, True, "obs"),
    "terminal": ColumnSpec(BOOL, False, ""),
    "truncated": ColumnSpec(BOOL, False, ""),
    "controller": ColumnSpec(I32, False, ""),
}
"""Every column, in field order, with its wire dtype, finiteness rule and shape."""


def _check_table() -> None:
    """The spec table names exactly the dataclass fields (checked at import)."""
    names = [f.name for f in fields(TransitionColumns)]
    if names != list(COLUMNS):
        raise TypeError(f"COLUMNS {list(COLUMNS)} != TransitionColumns fields {names}")


_check_table()
