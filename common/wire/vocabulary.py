"""The words every process shares: roles, episode outcomes and controllers, each defined once.

A role names a kind of process in key expressions (``alive/<role>/...``,
``stats/<role>/...``), in Stats messages and in the monitor's entity tree; an
outcome is how an episode ended, on the wire (EvalResult) and in rerun.
Both are ``StrEnum``: a member is its value wherever a string is expected
(keys, dict lookups, f-strings).

    >>> Role("actor") is Role.ACTOR, Outcome.TIMEOUT.terminal
    (True, False)
"""

from __future__ import annotations

from enum import IntEnum, StrEnum


class Role(StrEnum):
    LEARNER = "learner"
    ACTOR = "actor"
    EVALUATOR = "evaluator"
    LAUNCHER = "launcher"
    TRAINER = "trainer"
    """The serial trainer: acting and learning in one process, no network."""


ROLES: tuple[str, ...] = tuple(r.value for r in Role)


class Outcome(StrEnum):
    """How a step ended. Only REACHED and COLLIDED are terminal; TIMEOUT truncates."""

    RUNNING = "running"
    REACHED = "reached"
    COLLIDED = "collided"
    TIMEOUT = "timeout"

    @property
    def terminal(self) -> bool:
        return self in (Outcome.REACHED, Outcome.COLLIDED)


OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome if o is not Outcome.RUNNING)
"""The ways an episode ends (what an EvalResult may report)."""


class Controller(IntEnum):
    """Who chose an action: on the wire (the ``controller`` column of every
    transition), in the learner's switch statistics and in rerun.

    POLICY is the learned policy; PID is the goal-seeking guide (SAC's warm-up,
    one of DDPG_SG's guides); OBSTACLE_AVOIDANCE is DDPG_SG's third controller,
    which turns away from the nearest obstacle in front.
    """

    POLICY = 0
    PID = 1
    OBSTACLE_AVOIDANCE = 2

    @property
    def label(self) -> str:
        """The short name used in metric paths: policy, pid, oa."""
        return _CONTROLLER_LABELS[self]


_CONTROLLER_LABELS = {Controller.POLICY: "policy", Controller.PID: "pid", Controller.OBSTACLE_AVOIDANCE: "oa"}
