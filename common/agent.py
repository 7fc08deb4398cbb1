"""What every process that acts agrees on: the :class:`Agent` interface.

An agent turns observations into actions from numpy, loads the weights the
learner publishes, and says which controller chose each action. The learner's
:class:`~scenaug.learner.algorithm.Algorithm` trains; an agent acts. Both sides
meet here and in the weights' wire format, never by importing each other:
``algorithm.policy_weights()`` is exactly what ``agent.load_weights`` takes,
and ``algorithm.name`` (``algorithm.name`` in the config) picks the agent
(:func:`scenaug.actors.agent.make_agent`).

Call sequence in a rollout over K worlds::

    agent.load_weights(weights)                      # name -> float32 array, from the wire
    decision = agent.decide(obs, warmup=False)       # (K, 2) actions and (K,) controllers
    agent.episodes_started(np.array([3]))            # world 3 began a new episode
    agent.act(obs, deterministic=True)               # evaluation: the policy alone
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from scenaug.common.wire.vocabulary import Controller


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
