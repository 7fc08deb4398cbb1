"""TransitionSink (actors/sink.py) over real zenoh: a router as the learner, a client as the actor
(with its WeightClient where weights arrive during a wait for credit).

No mocks: the "learner" is a router session holding a learner liveliness token,
publishing Control and decoding what arrives on the actor's transitions key with
the learner's codec.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from scenaug.actors import sink as sink_module
from scenaug.common.algorithms.interface import make_agent
from scenaug.common.algorithms.sac.acting import SACAgent
from scenaug.actors.sink import ColumnQueue, TransitionSink
from scenaug.actors.weights import ControlState, WeightClient
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.networks import policy_weights
from scenaug.common.runs import Identity
from scenaug.common.transport import Subscription, Transport
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.messages import Control, PolicyWeights, TransitionBatch
from scenaug.common.wire.topics import Topics

WAIT_S = 10.0
OBS, ACT = 34, 2
TOPICS = Topics("sinktest")
IDENTITY = Identity("a0", "inc-1")
KEY = bytes(range(32))
CODEC = Codec(OBS, ACT)
SESSION = "s1"


def rows(start: int, n: int) -> TransitionColumns:
    """n transitions numbered start.. (the number is in episode_id and observation[:, 0])."""
    ids = np.arange(start, start + n)
    return TransitionColumns.of(
        episode_id=ids, step=np.zeros(n), rho=np.ones(n), policy_version=np.full(n, -1),
        observation=np.repeat(ids[:, None], OBS, 1), action=np.zeros((n, ACT)), reward=np.zeros(n),
        next_observation=np.zeros((n, OBS)), terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32),
    )  # fmt: skip


def test_column_queue_takes_one_tag_at_a_time() -> None:
    queue = ColumnQueue()
    queue.append(rows(0, 3), "")
    queue.append(rows(3, 3), "")
    queue.append(rows(6, 0), "")  # empty steps are not held
    queue.append(rows(6, 2), "g1")
    assert len(queue) == 8
    tag, head = queue.take(4)
    assert tag == "" and head.episode_id.tolist() == [0, 1, 2, 3]
    tag, head = queue.take(4)  # stops at the generation boundary
    assert tag == "" and head.episode_id.tolist() == [4, 5]
    tag, head = queue.take(4)
    assert tag == "g1" and head.episode_id.tolist() == [6, 7] and len(queue) == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Learner:
    """The learner's side of the wire, reduced to what the sink talks to."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.sub: Subscription = transport.subscribe(TOPICS.transitions(IDENTITY.actor_id))
        self.session = SESSION
        self.token = transport.liveliness_token(TOPICS.alive("learner", "learner", SESSION))

    def grant(self, control: ControlState, limit: int) -> None:
        """Publish credit up to ``limit`` until the actor's ControlState has it."""
        self._control(control, lambda: control.limit == limit, credit={IDENTITY.public.tag: limit})

    def ack(self, control: ControlState, position: int) -> None:
        """Acknowledge the actor's transitions below ``position`` until its ControlState has it."""
        self._control(control, lambda: control.acked == position, acked={IDENTITY.public.tag: position})

    def take(self, control: ControlState, position: int, version: int) -> None:
        """runtime.lockstep: say the actor's transitions below ``position`` are taken in, ``version`` follows."""
        self._control(control, lambda: control.taken_version(position) == version, version,
                      taken={IDENTITY.public.tag: position})  # fmt: skip

    def _control(
        self, control: ControlState, arrived: Callable[[], bool], policy_version: int = -1, **fields: dict[str, int]
    ) -> None:
        msg = Control(learner_generation="gen", learner_session=self.session, policy_version=policy_version,
                      warmup=True, stop=False, final=False, config_fingerprint="fp", **fields)  # type: ignore[arg-type]  # fmt: skip
        deadline = time.monotonic() + WAIT_S
        while not arrived():
            assert time.monotonic() < deadline, "the control message never arrived"
            self.transport.publish(TOPICS.control, CODEC.encode(msg))
            time.sleep(0.05)

    def restart(self, control: ControlState, session: str) -> None:
        """The learner process dies (its token goes) and a new one, ``session``, appears."""
        self.token.close()
        deadline = time.monotonic() + WAIT_S
        while control.learner_alive:
            assert time.monotonic() < deadline, "the actor never saw the learner go"
            time.sleep(0.02)
        self.session = session
        self.token = self.transport.liveliness_token(TOPICS.alive("learner", "learner", session))

    def receive(self, n: int) -> list[TransitionBatch]:
        out = []
        for _ in range(n):
            item = self.sub.recv(timeout_s=WAIT_S)
            assert item is not None, f"only {len(out)} of {n} batches arrived"
            out.append(CODEC.decode(item.payload, TransitionBatch))
        return out

    def nothing_more(self) -> bool:
        return self.sub.recv(timeout_s=0.3) is None


@pytest.fixture
def wire() -> Iterator[tuple[Learner, ZenohTransport]]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = ZenohTransport.open("router", listen=[endpoint])
    try:
        learner = Learner(router)
        client = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=WAIT_S)
        try:
            yield learner, client
        finally:
            client.close()
    finally:
        router.close()


def _control(client: Transport, window: int) -> ControlState:
    return ControlState(client, TOPICS, CODEC, IDENTITY, window, "fp")


def _sink(client: Transport, control: ControlState, stop: threading.Event, **kw: object) -> TransitionSink:
    return TransitionSink(client, TOPICS, CODEC, control, IDENTITY, KEY, "fp", 4, stop, **kw)  # type: ignore[arg-type]


def _wait_alive(control: ControlState) -> None:
    deadline = time.monotonic() + WAIT_S
    while not control.learner_alive:
        assert time.monotonic() < deadline, "the learner's token was never seen"
        time.sleep(0.02)


def test_full_batches_then_a_generation_change_then_the_final_flush(wire: tuple[Learner, ZenohTransport]) -> None:
    learner, client = wire
    stop = threading.Event()
    with _control(client, window=100) as control:
        _wait_alive(control)
        sink = _sink(client, control, stop)
        sink.add(rows(0, 3), "")
        assert (sink.sent, sink.pending) == (0, 3)
        sink.add(rows(3, 3), "")  # one full batch goes, 2 stay
        sink.add(rows(6, 2), "g1")  # a new generation: the 2 held go first, alone
        assert (sink.sent, sink.batches, sink.pending) == (6, 2, 2)
        sink.close()  # not stopping: close sends nothing
        assert sink.pending == 2
        stop.set()
        sink.close()
        assert (sink.sent, sink.batches, sink.pending, control.position) == (8, 3, 0, 8)
    got = learner.receive(3)
    assert [(b.batch_seq, b.first_seq, b.count, b.policy_generation) for b in got] == [
        (0, 0, 4, ""), (1, 4, 2, ""), (2, 6, 2, "g1")]  # fmt: skip
    assert np.concatenate([b.episode_id for b in got]).tolist() == list(range(8))
    assert np.concatenate([b.observation[:, 0] for b in got]).tolist() == list(range(8))
    assert {(b.actor_id, b.incarnation, b.config_fingerprint) for b in got} == {("a0", "inc-1", "fp")}
    assert learner.nothing_more()


def test_waits_for_credit_saying_why_then_sends(
    wire: tuple[Learner, ZenohTransport], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    learner, client = wire
    monkeypatch.setattr(sink_module, "NOTE_EVERY_S", 0.3)
    stop = threading.Event()
    waits: list[float] = []
    with _control(client, window=4) as control, caplog.at_level(logging.INFO, logger="scenaug.actor"):
        _wait_alive(control)
        sink = _sink(client, control, stop, on_wait=lambda: waits.append(time.monotonic()))
        adder = threading.Thread(target=sink.add, args=(rows(0, 8), ""))
        adder.start()
        assert [b.first_seq for b in learner.receive(1)] == [0]
        deadline = time.monotonic() + WAIT_S
        while not waits:  # throttled: it says so, and lets the actor publish its stats
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert adder.is_alive() and sink.pending == 4
        learner.grant(control, 8)
        adder.join(WAIT_S)
        assert not adder.is_alive()
    assert [(b.first_seq, b.count) for b in learner.receive(1)] == [(4, 4)]
    assert sink.sent == 8 and sink.credit_wait_s >= 0.3
    assert any("to send 4 transitions: learner present" in r.getMessage() for r in caplog.records)


def test_without_a_learner_it_holds_and_the_final_flush_ends_at_its_deadline(
    wire: tuple[Learner, ZenohTransport],
) -> None:
    learner, client = wire
    learner.token.close()  # the learner is gone
    stop = threading.Event()
    with _control(client, window=100) as control:
        sink = _sink(client, control, stop)
        stop.set()
        sink.add(rows(0, 5), "")  # no credit, stopping: returns holding everything
        t0 = time.monotonic()
        sink.close(timeout_s=0.4)
        assert 0.35 <= time.monotonic() - t0 < 3.0
        assert (sink.sent, sink.pending, control.position) == (0, 5, 0)
    assert learner.nothing_more()


def _sent_rows(batches: list[TransitionBatch]) -> list[tuple[int, list[int]]]:
    return [(b.first_seq, b.episode_id.tolist()) for b in batches]


def test_a_full_unacked_buffer_blocks_until_the_learner_acknowledges(wire: tuple[Learner, ZenohTransport]) -> None:
    """Credit allows 100, but only 8 sent transitions may wait for an acknowledgement: the
    actor blocks (holding its rows, dropping none) until the learner has some on disk."""
    learner, client = wire
    stop = threading.Event()
    with _control(client, window=100) as control:
        _wait_alive(control)
        sink = _sink(client, control, stop, unacked_max_rows=8)
        sink.add(rows(0, 8), "")
        adder = threading.Thread(target=sink.add, args=(rows(8, 4), ""))
        adder.start()
        assert [b.first_seq for b in learner.receive(2)] == [0, 4]
        assert learner.nothing_more() and adder.is_alive()  # full: 8 held, none acknowledged
        assert (sink.sent, sink.pending, sink.unacked.rows) == (8, 4, 8)
        learner.ack(control, 4)
        adder.join(WAIT_S)
        assert not adder.is_alive()
        assert _sent_rows(learner.receive(1)) == [(8, [8, 9, 10, 11])]
        assert (sink.sent, sink.unacked.start, sink.unacked.rows, sink.resent) == (12, 4, 8, 0)


def test_after_a_learner_restart_the_unacknowledged_are_resent_in_order(wire: tuple[Learner, ZenohTransport]) -> None:
    learner, client = wire
    stop = threading.Event()
    with _control(client, window=100) as control:
        _wait_alive(control)
        sink = _sink(client, control, stop)
        sink.add(rows(0, 12), "")
        assert [b.first_seq for b in learner.receive(3)] == [0, 4, 8]
        learner.ack(control, 4)  # the dying learner had 0..3 on disk
        learner.restart(control, "s2")
        adder = threading.Thread(target=sink.add, args=(rows(12, 4), ""))
        adder.start()
        adder.join(WAIT_S)
        assert not adder.is_alive()
        got = learner.receive(3)
        assert _sent_rows(got) == [(4, [4, 5, 6, 7]), (8, [8, 9, 10, 11]), (12, [12, 13, 14, 15])]
        assert [b.batch_seq for b in got] == [3, 4, 5]  # each message its own number
        assert learner.nothing_more()
        assert (sink.sent, sink.resent, control.position, control.rewinds) == (16, 8, 16, 1)


def test_weights_that_arrive_while_it_waits_for_credit_load_in_the_wait(
    wire: tuple[Learner, ZenohTransport], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A throttled actor takes the learner's new weights before its next credit
    grant: their arrival wakes the wait (ControlState.wake) and ``while_waiting``
    loads them, with the transitions held still waiting."""
    learner, client = wire
    monkeypatch.setattr(sink_module, "CREDIT_POLL_S", 3600.0)  # only a wake ends a wait before the grant
    cfg = Config()
    agent = make_agent(cfg, ObsLayout.from_env(cfg.env), seed=0)
    assert isinstance(agent, SACAgent)
    published = {k: v + 1.0 if k.endswith(".weight") else v for k, v in policy_weights(agent.policy).items()}
    msg = PolicyWeights(version=0, learner_generation="gen", learner_session=SESSION, learner_updates=1,
                        env_steps=4, tensors=published)  # fmt: skip
    stop = threading.Event()
    with (
        _control(client, window=4) as control,
        WeightClient(client, TOPICS, CODEC, agent, on_arrival=control.wake) as weights,
    ):
        _wait_alive(control)
        sink = _sink(client, control, stop, while_waiting=weights.update)
        adder = threading.Thread(target=sink.add, args=(rows(0, 8), ""), daemon=True)
        adder.start()
        assert [b.first_seq for b in learner.receive(1)] == [0]  # the second batch waits for credit
        deadline = time.monotonic() + WAIT_S
        while weights.version != 0:  # re-sent until the client's subscription is known to the router
            assert time.monotonic() < deadline, "the weights were not loaded while waiting for credit"
            learner.transport.publish(TOPICS.policy, CODEC.encode(msg))
            time.sleep(0.05)
        assert adder.is_alive() and sink.pending == 4 and control.position == 4
        loaded = policy_weights(agent.policy)
        assert all(np.array_equal(loaded[k], published[k]) for k in published)
        learner.grant(control, 8)
        adder.join(WAIT_S)
        assert not adder.is_alive()
    assert [(b.first_seq, b.count) for b in learner.receive(1)] == [(4, 4)]


def test_in_lockstep_each_batch_waits_for_the_learner_to_take_it(wire: tuple[Learner, ZenohTransport]) -> None:
    """runtime.lockstep: ``after_send`` runs after each new batch, and the actor's wait there
    ends only when this session's Control.taken reaches the batch's end; it names the version
    that follows. Credit allows all 8 rows, yet the second batch goes only after the first is taken."""
    learner, client = wire
    stop = threading.Event()
    versions: list[int | None] = []

    def after_send() -> None:
        version = None
        while version is None and not stop.is_set():
            version = control.wait_for_taken(control.position, timeout_s=0.2)
        versions.append(version)

    with _control(client, window=100) as control:
        _wait_alive(control)
        sink = _sink(client, control, stop, after_send=after_send)
        adder = threading.Thread(target=sink.add, args=(rows(0, 8), ""))
        adder.start()
        try:
            assert [b.first_seq for b in learner.receive(1)] == [0]
            assert learner.nothing_more() and adder.is_alive() and control.taken_version(4) is None
            learner.take(control, 4, version=3)
            assert [b.first_seq for b in learner.receive(1)] == [4]
            learner.take(control, 8, version=5)
            adder.join(WAIT_S)
            assert not adder.is_alive() and versions == [3, 5]
        finally:
            stop.set()
            adder.join(WAIT_S)
