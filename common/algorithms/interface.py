"""The two interfaces of an algorithm, which its folder implements and the loops drive:
the :class:`Agent` every process that acts runs (actors, evaluator, ``scenaug eval``,
the serial trainer), and the :class:`Algorithm` a learner trains, with the
:class:`Batch` it trains on. The sides meet here and in the weights' wire format,
never by importing each other: ``algorithm.policy_weights()`` is exactly what
``agent.load_weights`` takes. :func:`make_agent` builds the acting half that the
registry line of ``algorithm.name`` names (the learning half: ``scenaug.learner.algorithm``).

Call sequence in a rollout over K worlds::

    agent = make_agent(cfg, layout, seed)            # fresh weights; seed seeds its exploration
    agent.load_weights(weights)                      # name -> float32 array, from the wire
    decision = agent.decide(obs, warmup=False)       # (K, 2) actions and (K,) controllers
    agent.episodes_started(np.array([3]))            # world 3 began a new episode
    agent.act(obs, deterministic=True)               # evaluation: the policy alone, no noise nor guide
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from scenaug.common.augment import ObsLayout
from scenaug.common.config.method import algorithm_spec
from scenaug.common.config.sections import Config
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import Controller

if TYPE_CHECKING:  # torch is imported by the halves that compute, not by the interface every command reads
    import torch


class Decision(NamedTuple):
    """What a rollout executes in K worlds, and who chose it."""

    action: npt.NDArray[np.float32]
    """(K, 2) normalised (v, ω) in [-1, 1]."""
    controller: npt.NDArray[np.int32]
    """(K,) :class:`Controller` values."""


class Agent(Protocol):
    """The acting side of an algorithm (see the module docstring)."""

    def load_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Load published weights; raises WeightsError when they do not fit."""
        ...

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool) -> np.ndarray:
        """The policy's own action(s) for obs (dim,) or (N, dim): tanh(μ) when deterministic."""
        ...

    def decide(self, obs: npt.NDArray[np.floating], warmup: bool) -> Decision:
        """The training-time actions for K worlds (exploration, guides, switches)."""
        ...

    def episodes_started(self, worlds: npt.NDArray[np.intp]) -> None:
        """Reset whatever per-episode state these worlds hold (noise processes, held switches)."""
        ...


def controllers(k: int, who: Controller) -> npt.NDArray[np.int32]:
    """K copies of one controller, as the ``controller`` column wants them."""
    return np.full(k, int(who), dtype=np.int32)


def make_agent(cfg: Config, layout: ObsLayout, seed: int) -> Agent:
    """The agent of ``cfg.algorithm.name`` with freshly initialised weights (an actor
    loads the learner's before its first policy step); ``seed`` seeds its exploration."""
    return algorithm_spec(cfg.algorithm.name).load("acting")(cfg, layout, seed)


class Batch(NamedTuple):
    """A sampled minibatch as CPU float32 torch tensors (column views of one
    contiguous gather). ``rew`` and ``done`` have shape (B,); done is 1.0 for a
    terminal transition and 0.0 otherwise (including timeouts).

    A prioritized sample also carries the importance-sampling ``weight`` of
    each row and the ``rows`` it drew (for the new priorities);
    a uniform sample leaves both None."""

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor
    weight: torch.Tensor | None = None
    rows: npt.NDArray[np.int64] | None = None

    @property
    def transitions(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s, a, r, s', d)."""
        return self.obs, self.act, self.rew, self.next_obs, self.done

    def to(self, device: torch.device | str) -> Batch:
        """The same batch on ``device`` (a no-op on CPU)."""
        s, a, r, s2, d = (t.to(device, non_blocking=True) for t in self.transitions)
        weight = None if self.weight is None else self.weight.to(device, non_blocking=True)
        return Batch(s, a, r, s2, d, weight, self.rows)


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
