"""The learner's side of the served config: it answers ``config`` and join requests, and
records who joined the run with what (:mod:`scenaug.common.config.served` says which keys
may differ, and why).

    server = ConfigServer(cfg, topics, codec, rejections, admissions.admit)
    with server.serve(transport):          # two queryables, for as long as the learner runs
        ...                                # actors and the evaluator fetch and join
    summary["learner/joins"] = server.joins()

An actor's second join, holding its liveliness token, names its incarnation ``tag``: it is
then also an admission (:mod:`scenaug.learner.fleet.admission`), whose verdict carries the
incarnation's batch key, or a refusal (``retry`` when it may pass later: the id is alive).

A refused join is logged here as the same one line the joining process exits with
(:func:`~scenaug.common.config.served.refusal_line`); an accepted one as one info line
with its per-process overrides. Handlers run on transport threads: nothing they receive
can raise out of them (a garbled request is a counted rejection and a refusal).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any

from scenaug.common.config.sections import Config
from scenaug.common.errors import ConfigError, ScenaugError, SchemaError
from scenaug.common.runs import config_fingerprint
from scenaug.common.config.served import (
    JoinPlan, admission_line, config_from_values, plan_join, refusal_line, run_config_message,
)  # fmt: skip
from scenaug.common.transport import Transport
from scenaug.common.wire.messages import MAX_DIFFERENCES, MAX_TEXT_CHARS, ConfigJoin, JoinVerdict
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role
from scenaug.learner.fleet.admission import Admitted, Refused

MAX_REFUSALS_NOTED = 1024
"""Refusals remembered so as to log each once; beyond, they are forgotten (and may log again)."""
Admit = Callable[[str, str], Admitted | Refused]
"""Admission of (actor id, incarnation tag): :meth:`~scenaug.learner.fleet.admission.Admissions.admit`."""

log = logging.getLogger("scenaug.learner")


def _fit(text: str) -> str:
    """One printable line a JoinVerdict can carry (an error's text, whatever it quotes)."""
    line = "".join(ch if ch.isprintable() else "?" for ch in " ".join(text.split()))
    return line[:MAX_TEXT_CHARS]


class ConfigServer:
    """Serves the run's config and answers join requests."""

    def __init__(
        self, cfg: Config, topics: Topics, codec: Codec, rejections: RejectionCounter, admit: Admit | None = None
    ) -> None:
        self.cfg, self.topics, self.codec, self.rejections = cfg, topics, codec, rejections
        self.admit = admit
        """None: joins are not admissions (an actor's tagged join is refused)."""
        self.fingerprint = config_fingerprint(cfg)
        self._served = codec.encode(run_config_message(cfg))
        self._joins: dict[str, dict[str, Any]] = {}
        self._refused: set[tuple[str, str]] = set()
        self._lock = threading.Lock()

    def serve(self, transport: Transport) -> contextlib.ExitStack[bool | None]:
        """Declare the two queryables; closing the returned stack undeclares them."""
        stack = contextlib.ExitStack()
        stack.enter_context(transport.declare_queryable(self.topics.config, self.answer_config))
        stack.enter_context(transport.answer_requests(self.topics.all_config_joins, self.answer_join))
        return stack

    def answer_config(self, _key: str) -> bytes:
        return self._served

    def answer_join(self, key: str, payload: bytes) -> bytes | None:
        """A JoinVerdict for the request on ``key`` (no answer to a key that names nobody)."""
        try:
            role, sender = self.topics.parse_config_join(key)
        except ConfigError:
            return None
        try:
            request = self.codec.decode(payload, ConfigJoin)
            joiner = config_from_values(request.values, f"the config of {role} {sender}")
        except ScenaugError as err:
            if isinstance(err, SchemaError):
                self.rejections.record(self.topics.sender(key), err)
            return self._refuse(role, sender, "", (_fit(f"join request: {err}"),))
        plan = plan_join(self.cfg, joiner)
        texts = plan.texts(sender)[:MAX_DIFFERENCES]
        if plan.accepted:
            try:
                plan.effective()  # the joiner fails on this too, with the same line
            except ConfigError as err:
                texts = (_fit(str(err)),)
        if texts:
            return self._refuse(role, sender, request.source, texts)
        if request.tag:
            return self._admit(role, sender, request.tag)
        self._record(role, sender, request.source, plan, ())
        log.info(
            "%s %s: config accepted, %s (fingerprint %s); per-process overrides: %s%s", role, sender,
            f"its own ({request.source})" if request.source else "the learner's", self.fingerprint,
            plan.describe_overrides(), f"; the learner's values used for {', '.join(plan.ignored)}" if plan.ignored else "",
        )  # fmt: skip
        return self.codec.encode(JoinVerdict(accepted=True, fingerprint=self.fingerprint))

    def _admit(self, role: str, sender: str, tag: str) -> bytes:
        """The verdict on admitting incarnation ``tag`` of ``sender`` (its config was accepted)."""
        outcome = (
            self.admit(sender, tag) if self.admit is not None and role == Role.ACTOR
            else Refused(f"only an actor's incarnation is admitted, not a {role}'s", False)
        )  # fmt: skip
        if isinstance(outcome, Admitted):
            return self.codec.encode(JoinVerdict(accepted=True, fingerprint=self.fingerprint, batch_key=outcome.key.hex()))
        text = _fit(outcome.text)
        line = admission_line(role, sender, self.topics.run_id, text)
        with self._lock:  # once per (id, reason): a restarted actor asks again every half second
            first = (sender, text) not in self._refused
            if len(self._refused) >= MAX_REFUSALS_NOTED:
                self._refused.clear()
            self._refused.add((sender, text))
        if first and not outcome.quiet:
            log.error("%s", line)
        return self.codec.encode(JoinVerdict(accepted=False, fingerprint=self.fingerprint, differences=(text,),
                                             retry=outcome.retry))  # fmt: skip

    def _refuse(self, role: str, sender: str, source: str, texts: tuple[str, ...]) -> bytes:
        log.error("%s", refusal_line(role, sender, self.topics.run_id, texts))
        self._record(role, sender, source, None, texts)
        return self.codec.encode(JoinVerdict(accepted=False, fingerprint=self.fingerprint, differences=texts))

    def _record(self, role: str, sender: str, source: str, plan: JoinPlan | None, texts: tuple[str, ...]) -> None:
        entry: dict[str, Any] = {"config": source or Role.LEARNER, "accepted": not texts}
        if plan is not None:
            entry["overrides"] = dict(plan.overrides)
            entry["ignored"] = list(plan.ignored)
        else:
            entry["differences"] = list(texts)
        with self._lock:
            self._joins[f"{role}/{sender}"] = entry

    def joins(self) -> dict[str, dict[str, Any]]:
        """Per ``role/id``, its latest join: the config it came with ("learner": the served
        one), accepted or not, and its per-process overrides (or the differing keys)."""
        with self._lock:
            return {k: dict(v) for k, v in self._joins.items()}
