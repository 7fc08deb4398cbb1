"""The served config's wire messages: the run's config, a join request, and the verdict.

Messages like those of :mod:`scenaug.common.wire.messages` (the same
:class:`~scenaug.common.wire.messages.Message` base, ``SCHEMA_VERSION`` and codec),
in their own module so that each stays under 400 lines. Config values travel flat, in
``--set`` spelling (``{"env.reward": "sparse", ...}``); the wire checks their shape
(keys, scalar types, finite floats, printable text), and
:mod:`scenaug.common.config.served` whether they make a Config::

    learner:  config             -> RunConfig(fingerprint, values)
    actor:    config/join/<role>/<id>, payload ConfigJoin(values, source, tag)
    learner:  -> JoinVerdict(accepted, fingerprint, differences, batch_key, retry)

An actor joins twice: once to learn the config it runs with (``tag`` empty), then once per
incarnation, holding its liveliness token, to be admitted (``tag``: its incarnation tag). The
admission's verdict carries the incarnation's ``batch_key``; a query's reply goes only to the
querier, so nobody else who listens on the run's keys learns it (tests/integration/test_admission.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from scenaug.common.wire.checks import MessageError, Reason, check_bool, check_config_values, check_str, check_text, check_verdict
from scenaug.common.wire.messages import Message

ConfigValue = bool | int | float | str


@dataclass(frozen=True, kw_only=True)
class RunConfig(Message):
    """The run's config as the learner serves it on ``config``, and its fingerprint
    (which the receiver recomputes: a reply whose values are not its config's is refused)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"fingerprint": "scalar", "values": "scalar"}
    fingerprint: str
    values: dict[str, ConfigValue]

    def __post_init__(self) -> None:
        self._check_version()
        check_str("fingerprint", self.fingerprint)
        check_config_values("values", self.values)


@dataclass(frozen=True, kw_only=True)
class ConfigJoin(Message):
    """A join request on ``config/join/<role>/<id>`` (the key says who): the config the
    sender would run with, ``source``, its ``--config`` ("" when it took the learner's), and
    ``tag``, the incarnation tag an actor asks to be admitted with ("": the config alone)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"source": "scalar", "values": "scalar", "tag": "scalar"}
    source: str
    values: dict[str, ConfigValue]
    tag: str = ""

    def __post_init__(self) -> None:
        self._check_version()
        check_text("source", self.source, allow_empty=True)
        check_config_values("values", self.values)
        check_str("tag", self.tag, allow_empty=True)


@dataclass(frozen=True, kw_only=True)
class JoinVerdict(Message):
    """The learner's answer to a ConfigJoin: accepted, or refused with one text per differing
    key; ``fingerprint`` is the learner's, so an answer for another config is told apart.
    An admission (a ConfigJoin with a ``tag``) carries the incarnation's ``batch_key`` (hex:
    every batch's ``mac`` is keyed by it); ``retry`` marks a refusal that may pass later
    (the actor id is alive: an old incarnation whose token the zenoh lease has not yet ended)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "accepted": "scalar", "fingerprint": "scalar", "differences": "str_tuple", "batch_key": "scalar",
        "retry": "scalar",
    }  # fmt: skip
    accepted: bool
    fingerprint: str
    differences: tuple[str, ...] = ()
    batch_key: str = ""
    retry: bool = False

    def __post_init__(self) -> None:
        self._check_version()
        check_str("fingerprint", self.fingerprint)
        check_verdict(self.accepted, self.differences)
        check_str("batch_key", self.batch_key, allow_empty=True)
        check_bool("retry", self.retry)
        if self.batch_key and (not self.accepted or not all(c in "0123456789abcdef" for c in self.batch_key)):
            raise MessageError(Reason.VALUE, "batch_key: lowercase hex, and only in an acceptance")
        if self.retry and self.accepted:
            raise MessageError(Reason.VALUE, "retry: only a refusal may be retried")


__all__ = ["ConfigJoin", "ConfigValue", "JoinVerdict", "RunConfig"]
