"""The one interface between a training loop and an algorithm (Acme's learner side).

The serial trainer, the distributed learner service and the multi-seed path
drive every method through :class:`Algorithm` and nothing else:

    algo = make_algorithm(cfg, layout, seed)
    replay = make_replay(cfg, layout, seed)
    algo.observe(columns, source)          # every transition, as it is stored
    metrics = train_on(algo, replay, cfg)  # one update: sample, step, priorities back
    weights = algo.policy_weights()        # what the agent of algo.name loads
    state = algo.state_dict(); algo.load_state_dict(state)

The acting half is the :class:`~scenaug.common.agent.Agent` that
``scenaug.actors.agent.make_agent`` builds for ``algorithm.name``: the
learner never imports actors/ (nor they it); the two meet in the weights'
wire format, ``policy_weights()`` being exactly what ``load_weights`` takes.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.columns import TransitionColumns
from scenaug.learner.replay.uniform import Batch, ReplayBuffer


class Algorithm(Protocol):
    """What a training loop uses of a learning algorithm."""

    name: str
    """The ``algorithm.name`` it implements."""
    metric_names: tuple[str, ...]
    """The keys ``update`` returns (defined once, used as stats and rerun paths)."""

    @property
    def updates(self) -> int:
        """Completed ``update`` calls."""
        ...

    @property
    def policy_version(self) -> int:
        """How many times the acting policy changed (the version actors see)."""
        ...

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on ``batch``; returns ``metric_names`` (and extras)."""
        ...

    def priorities(self) -> np.ndarray | None:
        """New priorities of the last batch's rows (prioritized replay); None for uniform replay."""
        ...

    def observe(self, columns: TransitionColumns, source: str) -> dict[str, float]:
        """See transitions as they are stored (``source`` names the sending actor
        incarnation): DDPG_SG trains its switch on the episodes they finish.
        Returns metrics of any training this did (empty for SAC)."""
        ...

    def policy_weights(self) -> dict[str, np.ndarray]:
        """Name -> float32 array: everything the agent needs to act."""
        ...

    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...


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
    name = cfg.algorithm.name
    if name == "ddpg_sg":
        from scenaug.learner.ddpg_sg import DDPGSG

        return DDPGSG(layout, cfg, seed)
    if name == "sac_v2":
        from scenaug.learner.sac_v2 import SACv2

        return SACv2(layout, cfg.network, cfg.sac, seed)
    from scenaug.learner.reference import make_sac

    return make_sac(layout, cfg.network, cfg.sac, seed)


def make_replay(cfg: Config, layout: ObsLayout, seed: int) -> Replay:
    """Uniform replay, or the prioritized replay DDPG_SG's code uses; seeded from the run seed."""
    rng_seed = derive_seed(seed, "replay")
    if cfg.algorithm.name == "ddpg_sg":
        from scenaug.learner.replay.prioritized import PrioritizedReplay

        return PrioritizedReplay(layout.dim, ACTION_DIM, cfg.replay.capacity, rng_seed, cfg.ddpg)
    return ReplayBuffer(layout.dim, ACTION_DIM, cfg.replay.capacity, rng_seed)


def batch_size(cfg: Config) -> int:
    """The minibatch size of the configured algorithm."""
    return cfg.ddpg.batch_size if cfg.algorithm.name == "ddpg_sg" else cfg.sac.batch_size


def train_on(algo: Algorithm, replay: Replay, size: int) -> dict[str, float]:
    """One update on a fresh sample; a prioritized replay gets its new priorities back."""
    batch = replay.sample(size)
    metrics = algo.update(batch)
    priorities = algo.priorities()
    if priorities is not None and batch.rows is not None:
        replay.update_priorities(batch.rows, priorities)
    return metrics
