"""Policy weights and learner control as seen from an actor or the evaluator.

:class:`WeightClient` is the actor's VariableClient (Acme): transport callbacks
decode and stash the newest :class:`PolicyWeights`; the acting loop calls
:meth:`WeightClient.update` between steps, which loads them into the local
policy in well under a millisecond, so new weights never stall acting. A
joining process asks ``policy/latest`` once, and again whenever the learner's
control says a version exists that it has not seen (a missed broadcast).

:class:`ControlState` keeps the newest :class:`Control` and the learner's
liveliness, and turns the learner's cumulative credit into "may I send n more".
"""

from __future__ import annotations

import logging
import threading
import time

from scenaug.common.errors import SchemaError, ScenaugError
from scenaug.common.messages import Codec, Control, PolicyWeights
from scenaug.common.networks import Policy, load_policy_weights
from scenaug.common.topics import Topics
from scenaug.common.transport import Handle, Subscription, Transport

log = logging.getLogger(__name__)


class WeightClient:
    """Keeps ``policy`` at the newest weights the learner published."""

    def __init__(self, transport: Transport, topics: Topics, codec: Codec, policy: Policy) -> None:
        self.transport, self.topics, self.codec, self.policy = transport, topics, codec, policy
        self.version = -1
        self.generation = ""
        self.session = ""
        self.learner_updates = 0
        self.seen_at = 0.0
        self.rejected = 0
        self._pending: PolicyWeights | None = None
        self._lock = threading.Lock()
        self._sub: Subscription | None = None
        self._last_query = 0.0

    def __enter__(self) -> WeightClient:
        self._sub = self.transport.subscribe(self.topics.policy, self._on_weights)
        self.query_latest()
        return self

    def __exit__(self, *_exc: object) -> None:
        if self._sub is not None:
            self._sub.close()

    def _on_weights(self, _key: str, payload: bytes) -> None:
        try:
            msg = self.codec.decode(payload, PolicyWeights)
        except SchemaError as err:
            self.rejected += 1
            log.warning("rejected policy weights: %s", err)
            return
        with self._lock:
            newest = self._pending
            if newest is None or self._is_newer(msg, newest.learner_generation, newest.learner_session, newest.version):
                self._pending = msg

    @staticmethod
    def _is_newer(msg: PolicyWeights, generation: str, session: str, version: int) -> bool:
        # A new generation (fresh run on the same key) or a new learner process
        # (a resume re-issues versions from its checkpoint) always wins.
        return msg.learner_generation != generation or msg.learner_session != session or msg.version > version

    def query_latest(self, timeout_s: float = 1.0) -> None:
        """Ask ``policy/latest`` (rate limited to one query per second)."""
        now = time.monotonic()
        if now - self._last_query < 1.0:
            return
        self._last_query = now
        for payload in self.transport.get(self.topics.policy_latest, timeout_s=timeout_s):
            self._on_weights(self.topics.policy_latest, payload)

    def update(self) -> bool:
        """Load stashed weights if newer than the policy's; True when it changed."""
        with self._lock:
            msg, self._pending = self._pending, None
        if msg is None or not self._is_newer(msg, self.generation, self.session, self.version):
            return False
        try:
            load_policy_weights(self.policy, msg.tensors)
        except ScenaugError as err:  # WeightsError: names, shapes or limits differ
            self.rejected += 1
            log.warning("policy weights v%d do not fit this policy: %s", msg.version, err)
            return False
        self.version, self.generation, self.session = msg.version, msg.learner_generation, msg.learner_session
        self.learner_updates = msg.learner_updates
        self.seen_at = time.time()
        return True


class ControlState:
    """The newest learner Control, the learner's presence, and this incarnation's credit."""

    def __init__(
        self, transport: Transport, topics: Topics, codec: Codec, actor_id: str, incarnation: str,
        initial_window: int,
    ) -> None:
        self.transport, self.topics, self.codec = transport, topics, codec
        self.actor_id, self.incarnation = actor_id, incarnation
        self.initial_window = initial_window
        self.changed = threading.Condition()
        self.control: Control | None = None
        self.learner_alive = False
        self.session = ""
        self.sent_in_session = 0
        self.granted = initial_window
        self._handles: list[Subscription | Handle] = []

    def __enter__(self) -> ControlState:
        self._handles.append(self.transport.subscribe(self.topics.control, self._on_control))
        self._handles.append(
            self.transport.watch_liveliness(
                self.topics.all_alive("learner"), lambda _k: self._set_alive(True), lambda _k: self._set_alive(False)
            )
        )
        return self

    def __exit__(self, *_exc: object) -> None:
        for handle in reversed(self._handles):
            handle.close()

    def _set_alive(self, alive: bool) -> None:
        with self.changed:
            self.learner_alive = alive
            self.changed.notify_all()
        log.info("learner %s", "present" if alive else "gone: holding transitions until it returns")

    def _on_control(self, _key: str, payload: bytes) -> None:
        try:
            msg = self.codec.decode(payload, Control)
        except SchemaError as err:
            log.warning("rejected control message: %s", err)
            return
        with self.changed:
            if msg.learner_session != self.session:
                # A new learner process: its credit counts what it received, from zero.
                self.session = msg.learner_session
                self.sent_in_session = 0
                self.granted = self.initial_window
            grant = msg.credit.get(self.actor_id)
            if grant is not None and grant[0] == self.incarnation:
                self.granted = max(self.granted, grant[1])
            self.control = msg
            self.changed.notify_all()

    @property
    def warmup(self) -> bool:
        return self.control.warmup if self.control is not None else True

    @property
    def stop(self) -> bool:
        return self.control.stop if self.control is not None else False

    def describe(self) -> str:
        with self.changed:
            return (
                f"learner {'present' if self.learner_alive else 'absent'}, session {self.session or '-'}, "
                f"sent {self.sent_in_session} of {self.granted} granted"
            )

    def may_send(self, n: int) -> bool:
        return self.learner_alive and self.sent_in_session + n <= self.granted

    def wait_for_credit(self, n: int, timeout_s: float) -> bool:
        """Block until ``n`` more transitions may be sent (or timeout / stop)."""
        with self.changed:
            return self.changed.wait_for(lambda: self.may_send(n) or self.stop, timeout=timeout_s) and not self.stop

    def record_sent(self, n: int) -> None:
        with self.changed:
            self.sent_in_session += n
