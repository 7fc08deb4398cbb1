"""The agents: what an actor runs of each algorithm (the acting half of Acme's
learner/actor split; the interface is :class:`scenaug.common.agent.Agent`).

Every process that acts builds its agent here, from the config, and loads the
learner's published weights into it: the actors, the evaluator, ``scenaug
eval`` and the serial trainer, which loads its own learner's weights whenever
the policy version changes, exactly as an actor does. Evaluation uses
``act(obs, deterministic=True)``: the policy alone, no noise and no guide.
The agent comes from the acting half of the algorithm's folder, named by its
registry line (:func:`~scenaug.common.config.method.algorithm_spec`): an actor
never imports the learning half.

    agent = make_agent(cfg, layout, seed)
    agent.load_weights(algorithm.policy_weights())
"""

from __future__ import annotations

from scenaug.common.agent import Agent
from scenaug.common.augment import ObsLayout
from scenaug.common.config.method import algorithm_spec
from scenaug.common.config.sections import Config


def make_agent(cfg: Config, layout: ObsLayout, seed: int) -> Agent:
    """The agent of ``cfg.algorithm.name`` with freshly initialised weights
    (an actor loads the learner's before its first policy step); ``seed``
    seeds its exploration noise."""
    agent: Agent = algorithm_spec(cfg.algorithm.name).load("acting")(cfg, layout, seed)
    return agent
