"""Policy weights and learner control as seen from an actor or the evaluator.

:class:`WeightClient` is the actor's VariableClient (Acme): transport callbacks
decode and stash the newest :class:`PolicyWeights`; the acting loop calls
:meth:`WeightClient.update` between steps, which loads them into the local
policy in well under a millisecond, so new weights never stall acting. A
joining process asks ``policy/latest`` once, and again whenever the learner's
control says a version exists that it has not seen (a missed broadcast).

An actor spends most of a rate-limited run blocked on credit, not stepping
(85 % of the time in a 2-actor soak, bench/soak.py). So new weights also wake
that wait (``on_arrival`` = :meth:`ControlState.wake`) and the actor loads them
there: the publish-to-load delay is then the delivery time, not the time until
the next credit grant.

:class:`ControlState` keeps the newest :class:`Control` and the learner's
liveliness, and turns the learner's cumulative credit into "may I send n more".
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from scenaug.common.algorithms.interface import Agent
from scenaug.common.errors import ConfigError, SchemaError, ScenaugError
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import Control, PolicyWeights
from scenaug.common.runs import Identity, config_mismatch
from scenaug.common.wire.topics import Topics
from scenaug.common.transport import Handle, Subscription, Transport
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger(__name__)


class WeightClient:
    """Keeps ``agent`` at the newest weights the learner published."""

    def __init__(
        self, transport: Transport, topics: Topics, codec: Codec, agent: Agent,
        on_arrival: Callable[[], None] | None = None,
    ) -> None:
        """``on_arrival`` is called (on a transport thread) when newer weights than
        those stashed arrive, so a loop that waits elsewhere can load them."""
        self.transport, self.topics, self.codec, self.agent = transport, topics, codec, agent
        self.on_arrival = on_arrival
        self.version = -1
        self.generation = ""
        self.session = ""
        self.learner_updates = 0
        self.env_steps = 0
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
            newer = newest is None or self._is_newer(msg, newest.learner_generation, newest.learner_session, newest.version)
            if newer:
                self._pending = msg
        if newer and self.on_arrival is not None:
            self.on_arrival()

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
            self.agent.load_weights(msg.tensors)
        except ScenaugError as err:  # WeightsError: names, shapes or limits differ
            self.rejected += 1
            log.warning("policy weights v%d do not fit this policy: %s", msg.version, err)
            return False
        self.version, self.generation, self.session = msg.version, msg.learner_generation, msg.learner_session
        self.learner_updates = msg.learner_updates
        self.env_steps = msg.env_steps
        self.seen_at = time.time()
        return True


class ControlState:
    """The newest learner Control, the learner's presence, and this incarnation's credit.

    Credit is a position: the actor may send the transitions numbered below
    ``limit``. A learner session begins when its liveliness token appears (the
    key names the session), before any of its data or control can arrive; from
    there an implicit ``initial_window`` applies (the learner mirrors it when the
    first batch arrives), until that session's grant names this incarnation.
    The grant of the current session is then authoritative. A Control from a
    learner on another config is refused with
    :class:`~scenaug.common.errors.ConfigError` at the next :meth:`check`.

    ``acked`` is the learner's acknowledgement (``Control.acked``): the transitions
    below it are on its disk. Whenever a learner appears (a new session, or the same
    one back after an outage) the position rewinds to ``acked``, in the same step as
    the session change, so that everything sent since is sent again, in order (the
    sink keeps it: :mod:`scenaug.actors.unacked`); the learner stores each once.

        with ControlState(transport, topics, codec, identity, window, fingerprint) as control:
            while not control.may_send(n): control.wait_for_credit(n, timeout_s=0.2)
            if control.claim(first_seq, n): publish(batch(first_seq))   # first_seq: control.position
    """

    def __init__(
        self, transport: Transport, topics: Topics, codec: Codec, identity: Identity, initial_window: int,
        config_fingerprint: str,
    ) -> None:
        self.transport, self.topics, self.codec = transport, topics, codec
        self.identity, self.tag = identity, identity.public.tag
        self.initial_window = initial_window
        self.fingerprint = config_fingerprint
        self.changed = threading.Condition()
        self.control: Control | None = None
        self.learner_alive = False
        self.session = ""
        self.position = 0
        """Sequence number of the next transition to send (below ``sent_end`` after a rewind)."""
        self.sent_end = 0
        """Sequence number after the last transition ever sent: this incarnation's count."""
        self.acked = 0
        """The learner holds every transition below this on disk (``Control.acked``)."""
        self.rewinds = 0
        self.limit = initial_window
        self.mismatch: str | None = None
        self._woken = False
        self._handles: list[Subscription | Handle] = []

    def __enter__(self) -> ControlState:
        self._handles.append(self.transport.subscribe(self.topics.control, self._on_control))
        self._handles.append(
            self.transport.watch_liveliness(
                self.topics.all_alive(Role.LEARNER), lambda k: self._set_alive(k, True), lambda k: self._set_alive(k, False)
            )
        )
        return self

    def __exit__(self, *_exc: object) -> None:
        for handle in reversed(self._handles):
            handle.close()

    def _set_alive(self, key: str, alive: bool) -> None:
        session = self.topics.parse_alive(key)[2]
        with self.changed:
            if alive and session != self.session:
                # A new learner process: resend what it may not hold; it learns this
                # incarnation's position from the first batch, and mirrors the window.
                self.session = session
                self._rewind()
                self.limit = self.position + self.initial_window
            elif not alive and session != self.session:
                return  # an old session's token, gone after its successor appeared
            elif alive and not self.learner_alive:
                self._rewind()  # back after an outage: what was sent into it may be lost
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
            if msg.config_fingerprint != self.fingerprint:
                self.mismatch = config_mismatch(self.identity.actor_id, self.fingerprint, msg.config_fingerprint)
            limit = msg.credit.get(self.tag)
            if limit is not None and msg.learner_session == self.session:
                self.limit = limit
            acked = msg.acked.get(self.tag, 0)
            if self.acked < acked <= self.sent_end:  # never beyond what this incarnation sent
                self.acked = acked
            self.control = msg
            self.changed.notify_all()

    def check(self) -> None:
        """Raise ConfigError if the learner runs another config (its batches would be refused)."""
        if self.mismatch is not None:
            raise ConfigError(self.mismatch)

    @property
    def warmup(self) -> bool:
        return self.control.warmup if self.control is not None else True

    @property
    def stop(self) -> bool:
        return self.control.stop if self.control is not None else False

    @property
    def stage(self) -> int:
        """The run's stage the learner announces (0 before its first Control)."""
        return self.control.stage if self.control is not None else 0

    def wait_for_control(self, timeout_s: float) -> bool:
        """Block until a first Control has arrived (or timeout); True once one has."""
        with self.changed:
            return self.changed.wait_for(lambda: self.control is not None, timeout=timeout_s)

    def describe(self) -> str:
        with self.changed:
            return (
                f"learner {'present' if self.learner_alive else 'absent'}, session {self.session or '-'}, "
                f"at transition {self.position} of {self.limit} granted, {self.acked} acknowledged"
            )

    def may_send(self, n: int) -> bool:
        return self.learner_alive and self.mismatch is None and self.position + n <= self.limit

    def wait_for_credit(self, n: int, timeout_s: float, room: Callable[[int], bool] | None = None) -> bool:
        """Block until ``n`` more transitions may be sent and, if given, ``room(acked)`` holds
        (the sink's buffer of unacknowledged transitions), or timeout, stop or :meth:`wake`;
        True when they may be sent."""

        def ready() -> bool:
            return self.may_send(n) and (room is None or room(self.acked))

        with self.changed:
            self.changed.wait_for(lambda: ready() or self.stop or self._woken, timeout=timeout_s)
            self._woken = False
            return ready() and not self.stop

    def taken_version(self, position: int) -> int | None:
        """``runtime.lockstep``: the policy version that follows this incarnation's transitions
        below ``position``, once this session's learner says it took them in (``Control.taken``);
        None until then."""
        with self.changed:
            msg = self.control
            if msg is None or msg.learner_session != self.session or msg.taken.get(self.tag, 0) < position:
                return None
            return msg.policy_version

    def wait_for_taken(self, position: int, timeout_s: float) -> int | None:
        """Block until :meth:`taken_version` of ``position`` is known, or timeout, stop or :meth:`wake`."""
        with self.changed:
            self.changed.wait_for(
                lambda: self.taken_version(position) is not None or self.stop or self._woken, timeout=timeout_s
            )
            self._woken = False
            return self.taken_version(position)

    def wait_for_wake(self, timeout_s: float) -> None:
        """Block until :meth:`wake` (or timeout, or stop); a wake that came first ends it at once."""
        with self.changed:
            self.changed.wait_for(lambda: self._woken or self.stop, timeout=timeout_s)
            self._woken = False

    def wake(self) -> None:
        """End a :meth:`wait_for_credit` in progress now (any thread): the waiter has
        something else to do first, such as loading new weights."""
        with self.changed:
            self._woken = True
            self.changed.notify_all()

    def claim(self, first_seq: int, n: int) -> bool:
        """Take the ``n`` positions from ``first_seq`` to send, if that is still the position
        and credit allows (a learner appearing in between rewinds it: then False)."""
        with self.changed:
            if self.position != first_seq or not self.may_send(n):
                return False
            self.position += n
            self.sent_end = max(self.sent_end, self.position)
            return True

    def _rewind(self) -> None:
        if self.position > self.acked:
            self.position = self.acked
            self.rewinds += 1
