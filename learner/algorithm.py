"""The one construction point of a training loop's algorithm and replay (Acme's learner side).

The serial trainer, the distributed learner service and the multi-seed path
drive every method through :class:`~scenaug.common.algorithms.interface.Algorithm`
and nothing else, built from its registry line
(:func:`~scenaug.common.config.method.algorithm_spec`), never by testing a name:

    algo = make_algorithm(cfg, layout, seed)
    replay = make_replay(cfg, layout, seed)
    algo.observe(columns, source)          # every transition, as it is stored
    metrics = train_on(algo, replay, cfg)  # one update: sample, step, priorities back
    weights = algo.policy_weights()        # what the agent of algo.name loads
    state = algo.state_dict(); algo.load_state_dict(state)
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from scenaug.common.algorithms.interface import Algorithm, Batch
from scenaug.common.augment import ObsLayout
from scenaug.common.config.method import algorithm_spec
from scenaug.common.config.sections import Config
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.seeding import derive_seed
from scenaug.learner.replay.prioritized import PrioritizedReplay
from scenaug.learner.replay.uniform import ReplayBuffer


class Replay(Protocol):
    """What the loops use of a replay buffer (uniform or prioritized)."""

    def __len__(self) -> int: ...
    def add_batch(self, obs: Any, act: Any, rew: Any, next_obs: Any, done: Any) -> None: ...
    def sample(self, batch_size: int) -> Batch: ...
    def update_priorities(self, rows: np.ndarray, priorities: np.ndarray) -> None: ...
    def clear(self) -> None:
        """Forget every stored transition (``pretrain.keep_replay = false`` at a stage switch)."""
        ...

    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def make_algorithm(cfg: Config, layout: ObsLayout, seed: int) -> Algorithm:
    """The algorithm ``cfg.algorithm.name`` names: the one construction point of every loop."""
    return algorithm_spec(cfg.algorithm.name).load("learning")(cfg, layout, seed)


def make_replay(cfg: Config, layout: ObsLayout, seed: int) -> Replay:
    """The replay the algorithm's registry line asks for (uniform, or prioritized with
    ``[ddpg]``'s exponents, as DDPG_SG's code uses it); seeded from the run seed."""
    rng_seed = derive_seed(seed, "replay")
    if algorithm_spec(cfg.algorithm.name).replay == "prioritized":
        return PrioritizedReplay(layout.dim, ACTION_DIM, cfg.replay.capacity, rng_seed, cfg.ddpg)
    return ReplayBuffer(layout.dim, ACTION_DIM, cfg.replay.capacity, rng_seed)


def batch_size(cfg: Config) -> int:
    """The minibatch size of the configured algorithm: its config section's ``batch_size``."""
    return int(getattr(cfg, algorithm_spec(cfg.algorithm.name).section).batch_size)


def train_on(algo: Algorithm, replay: Replay, size: int) -> dict[str, float]:
    """One update on a fresh sample; a prioritized replay gets its new priorities back."""
    batch = replay.sample(size)
    metrics = algo.update(batch)
    priorities = algo.priorities()
    if priorities is not None and batch.rows is not None:
        replay.update_priorities(batch.rows, priorities)
    return metrics
