"""What a training loop and an algorithm's learning half agree on: the minibatch
they pass and the :class:`Algorithm` interface every learner implements.

Both live in common/ because the algorithm folders (``common/algorithms/<name>/``)
implement them and the loops in learner/ and deploy/ drive them; the acting
half's interface is :class:`scenaug.common.agent.Agent`. Call sequence::

    algo = make_algorithm(cfg, layout, seed)   # scenaug.learner.algorithm, via the registry
    algo.observe(columns, source)              # every transition, as it is stored
    metrics = algo.update(replay.sample(size))
    weights = algo.policy_weights()            # exactly what the agent's load_weights takes
    state = algo.state_dict(); algo.load_state_dict(state)
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.wire.columns import TransitionColumns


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
