"""Every zenoh key expression of a run, built and parsed in one place.

All keys live under ``scenaug/<run_id>/`` so that two runs can share a router
and an ACL can grant per-run rights with one ``scenaug/*/...`` rule::

    >>> t = Topics("run1")
    >>> t.transitions("actor-3")
    'scenaug/run1/transitions/actor-3'
    >>> t.actor_from_transitions_key("scenaug/run1/transitions/actor-3")
    'actor-3'
    >>> t.alive("actor", "actor-3", "9f2c")
    'scenaug/run1/alive/actor/actor-3/9f2c'
    >>> t.parse_alive("scenaug/run1/alive/actor/actor-3/9f2c")
    ('actor', 'actor-3', '9f2c')
    >>> t.config_join("actor", "actor-3")
    'scenaug/run1/config/join/actor/actor-3'
    >>> t.parse_config_join("scenaug/run1/config/join/actor/actor-3")
    ('actor', 'actor-3')

Ids are single key chunks: they may not contain the zenoh wildcard and
separator characters, so an actor cannot name itself ``*`` and receive or
spoof another actor's data.
"""

from __future__ import annotations

from dataclasses import dataclass

from scenaug.common.errors import ConfigError
from scenaug.common.wire.messages import id_problem
from scenaug.common.wire.vocabulary import ROLES

ROOT = "scenaug"

def validate_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a valid single key chunk, else raise ConfigError
    (the rule, and :data:`~scenaug.common.wire.messages.MAX_ID_CHARS`, are :func:`~scenaug.common.wire.messages.id_problem`)."""
    problem = id_problem(value)
    if problem is not None:
        shown = f"{value[:20]!r}..." if isinstance(value, str) and len(value) > 20 else repr(value)
        raise ConfigError(f"{what} {shown}: {problem}")
    return value


def validate_role(role: str) -> str:
    if role not in ROLES:
        raise ConfigError(f"role {role!r}: must be one of {', '.join(ROLES)}")
    return role


@dataclass(frozen=True)
class Topics:
    """The key expressions of one run (docs/ARCHITECTURE.md draws them)."""

    run_id: str

    def __post_init__(self) -> None:
        validate_id(self.run_id, "run id")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run_id}"

    @property
    def everything(self) -> str:
        """All keys of this run (monitoring)."""
        return f"{self.prefix}/**"

    def transitions(self, actor_id: str) -> str:
        return f"{self.prefix}/transitions/{validate_id(actor_id, 'actor id')}"

    @property
    def all_transitions(self) -> str:
        """What the learner subscribes to."""
        return f"{self.prefix}/transitions/*"

    @property
    def policy(self) -> str:
        return f"{self.prefix}/policy"

    @property
    def policy_latest(self) -> str:
        """The learner's queryable that answers with the current weights."""
        return f"{self.prefix}/policy/latest"

    @property
    def config(self) -> str:
        """The learner's queryable that answers with the run's config (a RunConfig)."""
        return f"{self.prefix}/config"

    def config_join(self, role: str, sender_id: str) -> str:
        """Where an actor or evaluator asks to join (a ConfigJoin; the answer is a JoinVerdict)."""
        return f"{self.prefix}/config/join/{validate_role(role)}/{validate_id(sender_id)}"

    @property
    def all_config_joins(self) -> str:
        """What the learner answers join requests on."""
        return f"{self.prefix}/config/join/*/*"

    @property
    def control(self) -> str:
        return f"{self.prefix}/control"

    def stats(self, role: str, sender_id: str) -> str:
        return f"{self.prefix}/stats/{validate_role(role)}/{validate_id(sender_id)}"

    @property
    def all_stats(self) -> str:
        return f"{self.prefix}/stats/**"

    @property
    def eval(self) -> str:
        return f"{self.prefix}/eval"

    def alive(self, role: str, sender_id: str, tag: str) -> str:
        """A liveliness token key, held for as long as the process lives. ``tag``
        names the process start (an actor's incarnation tag), so that a peer seen
        leaving and coming back is told apart from a restarted one."""
        return f"{self.prefix}/alive/{validate_role(role)}/{validate_id(sender_id)}/{validate_id(tag, 'tag')}"

    def all_alive(self, role: str | None = None) -> str:
        if role is None:
            return f"{self.prefix}/alive/*/*/*"
        return f"{self.prefix}/alive/{validate_role(role)}/*/*"

    def _tail(self, key: str, section: str, chunks: int) -> list[str]:
        head = f"{self.prefix}/{section}/"
        rest = key[len(head) :].split("/") if key.startswith(head) else []
        if len(rest) != chunks or not all(rest):
            raise ConfigError(f"key {key!r}: not a {section} key of run {self.run_id!r}")
        return rest

    def actor_from_transitions_key(self, key: str) -> str:
        return self._tail(key, "transitions", 1)[0]

    def parse_alive(self, key: str) -> tuple[str, str, str]:
        """``(role, id, tag)`` of a liveliness key."""
        role, sender_id, tag = self._tail(key, "alive", 3)
        return role, validate_id(sender_id), validate_id(tag, "tag")

    def parse_config_join(self, key: str) -> tuple[str, str]:
        """``(role, id)`` of a join request's key (ConfigError for any other key)."""
        role, sender_id = self._tail(key, "config/join", 2)
        return validate_role(role), validate_id(sender_id)

    def parse_stats(self, key: str) -> tuple[str, str]:
        role, sender_id = self._tail(key, "stats", 2)
        return role, sender_id

    def sender(self, key: str) -> str:
        """The key suffix that names who sent a payload, e.g. ``transitions/actor-3``.

        Used to attribute rejected payloads (even garbage that names nobody).
        """
        head = self.prefix + "/"
        return key[len(head) :] if key.startswith(head) else key
