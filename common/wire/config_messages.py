"""The served config's wire messages: the run's config, a join request, and the verdict.

Messages like those of :mod:`scenaug.common.wire.messages` (the same
:class:`~scenaug.common.wire.messages.Message` base, ``SCHEMA_VERSION`` and codec),
in their own module so that each stays under 400 lines. Config values travel flat, in
``--set`` spelling (``{"env.reward": "sparse", ...}``); the wire checks their shape
(keys, scalar types, finite floats, printable text), and
:mod:`scenaug.common.served_config` whether they make a Config::

    learner:  config             -> RunConfig(fingerprint, values)
    actor:    config/join/<role>/<id>, payload ConfigJoin(fingerprint, values, source)
    learner:  -> JoinVerdict(accepted, fingerprint, differences)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from scenaug.common.wire.checks import check_config_values, check_str, check_text, check_verdict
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
    sender would run with, and ``source``, its ``--config`` ("" when it took the learner's)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"source": "scalar", "values": "scalar"}
    source: str
    values: dict[str, ConfigValue]

    def __post_init__(self) -> None:
        self._check_version()
        check_text("source", self.source, allow_empty=True)
        check_config_values("values", self.values)


@dataclass(frozen=True, kw_only=True)
class JoinVerdict(Message):
    """The learner's answer to a ConfigJoin: accepted, or refused with one text per differing
    key; ``fingerprint`` is the learner's, so an answer for another config is told apart."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"accepted": "scalar", "fingerprint": "scalar", "differences": "str_tuple"}
    accepted: bool
    fingerprint: str
    differences: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self._check_version()
        check_str("fingerprint", self.fingerprint)
        check_verdict(self.accepted, self.differences)


__all__ = ["ConfigJoin", "ConfigValue", "JoinVerdict", "RunConfig"]
