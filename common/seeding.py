"""Derived random streams: every generator in a run comes from the run seed.

A run has one integer seed. Each consumer (an actor, one of its worlds, the
evaluator, ...) names its stream by a tuple of keys, and gets an independent,
reproducible generator through :class:`numpy.random.SeedSequence` spawn keys.
Two processes that derive the same keys get the same stream; different keys
give statistically independent streams, which is why we never add offsets to
seeds by hand (``seed + actor_id`` collides across runs: run 1/actor 0 equals
run 0/actor 1).

    >>> a = derive_rng(7, "actor", 3).random()
    >>> b = derive_rng(7, "actor", 3).random()
    >>> a == b
    True
    >>> derive_seed(7, "actor", 3) != derive_seed(7, "actor", 4)
    True
"""

from __future__ import annotations

import zlib

import numpy as np

Key = int | str


def _key_to_int(key: Key) -> int:
    # Strings map through CRC32 so that keys are stable across processes and
    # Python versions (the builtin hash() is salted per process).
    if isinstance(key, bool) or not isinstance(key, (int, str)):
        raise TypeError(f"seed keys must be int or str, got {key!r}")
    if isinstance(key, str):
        return zlib.crc32(key.encode("utf-8"))
    if key < 0:
        raise ValueError(f"integer seed keys must be >= 0, got {key}")
    return key


def seed_sequence(run_seed: int, *keys: Key) -> np.random.SeedSequence:
    """The SeedSequence of stream ``keys`` under ``run_seed``."""
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or run_seed < 0:
        raise ValueError(f"run seed must be an int >= 0, got {run_seed!r}")
    return np.random.SeedSequence(entropy=run_seed, spawn_key=tuple(_key_to_int(k) for k in keys))


def derive_seed(run_seed: int, *keys: Key) -> int:
    """A 63-bit integer seed for stream ``keys``, for APIs that take an int
    (``env.reset(seed=...)``, ``torch.manual_seed``)."""
    state = seed_sequence(run_seed, *keys).generate_state(1, np.uint64)
    return int(state[0]) & ((1 << 63) - 1)


def derive_rng(run_seed: int, *keys: Key) -> np.random.Generator:
    """An independent numpy Generator for stream ``keys`` under ``run_seed``."""
    return np.random.default_rng(seed_sequence(run_seed, *keys))
