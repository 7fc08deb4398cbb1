"""Identities, credit and forgery with real processes (issue 22, items 4, 5 and 7).

A real learner (the zenoh router on loopback, no ACL: the default set-up) and real
``scenaug actor`` processes, beside a hostile zenoh client in the test process that
anyone on the host could run: it reads every key, publishes on any, holds tokens and
joins. Each attack is measured against the honest actors' throughput (``actor/sent``
per second from their own stats) before it, with a generous bound, and the learner's
state and counters are read from its stats and run directory.

    pytest -s tests/integration/test_admission.py     # prints the figures
"""

from __future__ import annotations

import json
import queue
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from scenaug.common.errors import SchemaError
from scenaug.common.runs import Identity, incarnation_tag, new_incarnation
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import ConfigJoin, JoinVerdict, RunConfig, TransitionBatch
from scenaug.common.wire.topics import Topics

from .conftest import Proc, Processes, SMALL_NETS, StatsProbe, free_port, loopback, read_json, wait_for

CODEC = Codec(34, 2)
FAST = [
    "--seed", "3", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100",
    "--set", "limiter.tolerance=200",  # the insert cap binds: 6 silent windows of 64 would stop every grant
    "--set", "limiter.idle_credit_s=2", "--set", "limiter.max_incarnations=16", *SMALL_NETS,
]  # fmt: skip
HONEST = ("a0", "a1")
WINDOW_S = 6.0
"""How long each throughput is measured."""


class Hostile:
    """A local zenoh client beside the fleet: no account, no ACL (the default loopback set-up)."""

    def __init__(self, endpoint: str, run_id: str) -> None:
        self.topics = Topics(run_id)
        self.transport = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=30.0)
        served = self.transport.get(self.topics.config, timeout_s=5.0)
        self.config = CODEC.decode(served[0], RunConfig)
        self.tokens: list[Any] = []

    def token(self, actor_id: str, tag: str) -> Any:
        handle = self.transport.liveliness_token(self.topics.alive("actor", actor_id, tag))
        self.tokens.append(handle)
        return handle

    def join(self, actor_id: str, tag: str) -> JoinVerdict:
        request = CODEC.encode(ConfigJoin(source="", values=self.config.values, tag=tag))
        replies = self.transport.get(self.topics.config_join("actor", actor_id), timeout_s=5.0, payload=request)
        return CODEC.decode(replies[0], JoinVerdict)

    def batch(self, ident: Identity, first_seq: int, n: int = 64, key: bytes | None = None, mac: str = "") -> bytes:
        """A valid batch of ``ident`` on the run's config, signed with ``key`` (else carrying ``mac``)."""
        obs = np.random.default_rng(first_seq).uniform(0.0, 0.5, (n, 34))
        batch = TransitionBatch.build(
            actor_id=ident.actor_id, incarnation=ident.incarnation, batch_seq=first_seq // n, first_seq=first_seq,
            config_fingerprint=self.config.fingerprint, episode_id=np.zeros(n), step=np.arange(n), rho=np.ones(n),
            policy_version=np.full(n, -1), observation=obs, action=np.zeros((n, 2)), reward=np.zeros(n),
            next_observation=obs, terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.ones(n), mac=mac,
        )  # fmt: skip
        return CODEC.encode(batch.signed(key) if key is not None else batch)

    def publish(self, actor_id: str, payload: bytes) -> None:
        self.transport.publish(self.topics.transitions(actor_id), payload)

    def close(self) -> None:
        for handle in self.tokens:
            handle.close()
        self.transport.close()


@dataclass
class Run:
    root: Path
    endpoint: str
    run_id: str
    procs: Processes
    learner: Proc
    probe: StatsProbe
    common: list[str]
    actors: dict[str, Proc] = field(default_factory=dict)

    def start_actor(self, actor_id: str, *extra: str) -> Proc:
        return self.procs.start(f"actor-{actor_id}", ["actor", "--connect", self.endpoint, "--actor-id", actor_id,
                                                     *extra, *self.common], self.root)  # fmt: skip

    def rejected(self, reason: str) -> int:
        return int(self.probe.learner().get(f"learner/rejected/{reason}", 0))

    def keys(self) -> list[list[str]]:
        path = self.root / self.run_id / "incarnation_keys.json"
        return list(json.loads(path.read_text())) if path.exists() else []

    def rate(self, actor_id: str, since: float, until: float) -> float:
        """Transitions per second ``actor_id`` sent between ``since`` and ``until`` (wall clock)."""
        points = [(t, float(m.get("actor/sent", 0))) for t, m in self.probe.series("actor", actor_id) if since <= t <= until]
        if len(points) < 2:
            return 0.0
        (t0, s0), (t1, s1) = points[0], points[-1]
        return (s1 - s0) / max(1e-6, t1 - t0)

    def honest_rate(self, seconds: float = WINDOW_S) -> float:
        """The honest actors' rows/s over the next ``seconds``."""
        t0 = time.time()
        time.sleep(seconds)  # a measurement window, not a wait for an event
        t1 = time.time()
        return sum(self.rate(a, t0, t1) for a in HONEST)


def start_run(root: Path, run_id: str, budget: int, procs: Processes) -> Run:
    endpoint = loopback(free_port())
    common = [*FAST, "--run-dir", str(root), "--run-id", run_id]
    learner = procs.start("learner", ["learner", "--listen", endpoint, "--steps", str(budget), *common], root)
    probe = StatsProbe(endpoint, run_id)
    run = Run(root, endpoint, run_id, procs, learner, probe, common)
    for a in HONEST:
        run.actors[a] = run.start_actor(a)
    probe.wait_for(
        lambda: probe.learner().get("learner/updates", 0) > 0
        and all(probe.latest("actor", a).get("actor/sent", 0) > 0 for a in HONEST),
        120, "training with both honest actors sending",
    )  # fmt: skip
    return run


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    root = tmp_path_factory.mktemp("admission")
    with Processes() as procs:
        fleet = start_run(root, "adm", 10**7, procs)
        try:
            yield fleet
        finally:
            fleet.probe.close()


@pytest.fixture
def hostile(run: Run) -> Iterator[Hostile]:
    client = Hostile(run.endpoint, run.run_id)
    try:
        yield client
    finally:
        client.close()


@pytest.mark.slow
def test_tokens_and_joins_that_never_send_do_not_starve_the_fleet(run: Run, hostile: Hostile) -> None:
    """Item 5: 20 tokens that never join, and 6 admitted incarnations that never send (6 x 64
    unused rows, beyond the 200-update tolerance), beside the honest actors."""
    before = run.honest_rate()
    for i in range(20):
        hostile.token(f"silent-{i}", incarnation_tag(new_incarnation()))
    for i in range(6):
        tag = incarnation_tag(new_incarnation())
        hostile.token(f"idle-{i}", tag)
        verdict = wait_for(lambda tag=tag, i=i: (v := hostile.join(f"idle-{i}", tag)).accepted and v, 10, "admission")
        assert len(bytes.fromhex(verdict.batch_key)) == 32
    time.sleep(2.5)  # limiter.idle_credit_s = 2: the silent windows are reclaimed from here on
    during = run.honest_rate()
    print(f"\nhonest rows/s: {before:.0f} before, {during:.0f} with 20 silent tokens and 6 silent admitted incarnations")
    assert during >= 0.4 * before, (before, during)


@pytest.mark.slow
def test_minted_incarnations_are_rejected_and_do_not_starve_the_fleet(run: Run, hostile: Hostile) -> None:
    """Item 4: a fresh incarnation per 64-row batch, at 200 batches/s, with and without a token."""
    before = run.honest_rate()
    identity0, inserted0 = run.rejected("identity"), int(run.probe.learner()["learner/inserted"])
    sent = 0
    t0 = time.time()
    deadline = t0 + WINDOW_S
    while time.time() < deadline:
        ident = Identity("mint", new_incarnation())
        if sent % 2:
            hostile.token("mint", ident.public.tag)  # a token without a join gets nothing either
        hostile.publish("mint", hostile.batch(ident, 0))
        sent += 1
        time.sleep(0.005)
    during = sum(run.rate(a, t0, time.time()) for a in HONEST)
    counted = wait_for(lambda: (n := run.rejected("identity") - identity0) >= sent * 0.9 and n, 20, "rejections counted")
    honest_inserted = int(run.probe.learner()["learner/inserted"]) - inserted0
    print(f"\nhonest rows/s: {before:.0f} before, {during:.0f} while {sent} incarnations were minted "
          f"({counted} rejected as identity)")  # fmt: skip
    assert during >= 0.4 * before, (before, during)
    assert honest_inserted <= (time.time() - t0 + 5) * 2 * before + 1024  # no minted row among the inserts


@pytest.mark.slow
def test_a_forged_batch_is_rejected_and_the_key_reaches_only_its_actor(run: Run, hostile: Hostile) -> None:
    """Item 7b: a listener on every key of the run sees a1's batches, never its key; batches it
    forges from them (the next sequence numbers, the old mac, no mac, another key) are rejected
    as forged, and a1's own rows go on being stored (no duplicate)."""
    seen: list[bytes] = []
    armed, caught = threading.Event(), queue.SimpleQueue[TransitionBatch]()

    def listen(_key: str, payload: bytes) -> None:
        seen.append(payload)
        if armed.is_set() and _is_batch_of(payload, "a2"):
            armed.clear()
            caught.put(CODEC.decode(payload, TransitionBatch))

    hostile.transport.subscribe(hostile.topics.everything, listen)
    late = run.start_actor("a2")  # joins while the listener listens
    wait_for(lambda: any(r[0] == "a2" for r in run.keys()), 60, "a2 admitted")
    wait_for(lambda: run.probe.latest("actor", "a2").get("actor/sent", 0) > 0, 60, "a2 sending")
    key = bytes.fromhex(next(r[2] for r in run.keys() if r[0] == "a2"))
    forged0, duplicate0 = run.rejected("forged"), run.rejected("duplicate")
    armed.set()
    real = caught.get(timeout=20)  # the next sequence numbers, forged before a2 sends them
    ident, start = Identity("a2", real.incarnation), real.first_seq + real.count
    hostile.publish("a2", hostile.batch(ident, start, n=real.count, mac=real.mac))
    hostile.publish("a2", hostile.batch(ident, start, n=real.count))
    hostile.publish("a2", hostile.batch(ident, start, n=real.count, key=bytes(32)))
    wait_for(lambda: run.rejected("forged") - forged0 >= 3, 20, "3 forged batches rejected")
    sent_then = int(run.probe.latest("actor", "a2")["actor/sent"])
    wait_for(lambda: run.probe.latest("actor", "a2").get("actor/sent", 0) > sent_then + 256, 60, "a2 sending on")
    assert run.rejected("duplicate") == duplicate0, "a2's real rows were refused"
    assert all(key not in payload and key.hex().encode() not in payload for payload in list(seen))
    late.send(signal.SIGTERM)
    assert late.wait(30) in (0, 130)  # SIGTERM: interrupted, cleanly


def _is_batch_of(payload: bytes, actor_id: str) -> bool:
    try:
        return CODEC.decode(payload, TransitionBatch).actor_id == actor_id
    except SchemaError:  # any other message on the run's keys
        return False


@pytest.mark.slow
def test_a_second_actor_with_a_live_id_is_refused_with_one_line(run: Run) -> None:
    """Item 7a: a0 is alive; another ``--actor-id a0`` exits non-zero with one line naming the id."""
    second = run.start_actor("a0", "--connect-timeout", "4")
    code = second.wait(90)
    errors = [line for line in second.output().splitlines() if ": error: " in line]
    assert code != 0 and len(errors) == 1, second.output()[-2000:]
    assert "'a0'" in errors[0] and "already alive" in errors[0] and "another --actor-id" in errors[0], errors
    assert run.learner.output().count("actor id 'a0' is already alive") == 1  # logged once by the learner
    assert run.actors["a0"].running()


@pytest.mark.slow
def test_an_actor_restarted_while_its_old_token_lingers_is_admitted(run: Run) -> None:
    """Item 7a, a legitimate restart: the old a3 is frozen (its token stays until the zenoh lease
    ends it), the new a3 waits for that, is admitted and sends; then the same after a SIGKILL."""
    old = run.start_actor("a3")
    wait_for(lambda: run.probe.latest("actor", "a3").get("actor/sent", 0) > 0, 60, "a3 sending")
    first = run.probe.latest("actor", "a3")["actor/incarnation"]
    old.send(signal.SIGSTOP)
    t0 = time.time()
    new = run.start_actor("a3")
    wait_for(lambda: run.learner.output().count("actor a3 admitted") >= 2, 45, "the new a3 admitted")
    admitted_s = time.time() - t0
    wait_for(lambda: (m := run.probe.latest("actor", "a3")).get("actor/incarnation") != first
             and m.get("actor/sent", 0) > 0, 30, "the new a3 sending")  # fmt: skip
    assert new.running()
    old.kill()
    new.kill()  # SIGKILL: its token goes with its session, and a restart is admitted at once
    t1 = time.time()
    again = run.start_actor("a3")
    wait_for(lambda: run.learner.output().count("actor a3 admitted") >= 3, 45, "a3 admitted after the SIGKILL")
    print(f"\nrestarted a3 admitted after {admitted_s:.1f} s (frozen old process), {time.time() - t1:.1f} s (killed)")
    assert again.running()
    again.send(signal.SIGTERM)


@pytest.mark.slow
def test_sessions_that_join_and_leave_leave_bounded_state(run: Run) -> None:
    """Item 4: 50 zenoh sessions, each joins, sends one signed batch and leaves: the learner keeps
    at most limiter.max_incarnations (16) keys and reservations, and takes each batch once."""
    accepted0 = int(run.probe.learner()["learner/inserted"])
    for i in range(50):
        client = Hostile(run.endpoint, run.run_id)
        try:
            ident = Identity(f"churn-{i}", new_incarnation())
            client.token(ident.actor_id, ident.public.tag)
            verdict = wait_for(lambda c=client, w=ident: (v := c.join(w.actor_id, w.public.tag)).accepted and v, 10, "join")
            client.publish(ident.actor_id, client.batch(ident, 0, n=16, key=bytes.fromhex(verdict.batch_key)))
            client.transport.get(client.topics.config, timeout_s=2.0)  # a round trip: the batch was routed
        finally:
            client.close()
    wait_for(lambda: len(run.keys()) <= 16, 20, "at most 16 keys kept")
    reserved = json.loads((run.root / run.run_id / "credit_reserved.json").read_text())
    assert len(run.keys()) <= 16 and len(reserved) <= 16 + 8, (len(run.keys()), len(reserved))
    assert int(run.probe.learner()["learner/inserted"]) > accepted0


@pytest.mark.slow
def test_minting_cannot_spend_past_the_budget(tmp_path: Path) -> None:
    """Item 4: with a 1,500-step budget, a client minting incarnations as fast as it can until
    the learner ends: the learner stores no row of theirs, and ``inserted`` stays within the
    honest actors' credit of the budget. (Each minted batch costs the learner a decode and a
    refusal: a larger budget only makes the flood, and the test, longer.)"""
    budget = 1500
    with Processes() as procs:
        run = start_run(tmp_path, "mint", budget, procs)
        hostile = Hostile(run.endpoint, run.run_id)
        try:
            minted = 0
            while run.learner.running() and minted < 20000:
                ident = Identity("a0", new_incarnation())
                hostile.publish("a0", hostile.batch(ident, 0))
                minted += 1
                time.sleep(0.004)
            assert run.learner.wait(120) == 0
        finally:
            hostile.close()
            run.probe.close()
        summary = read_json(tmp_path / "mint" / "learner_summary.json")
    inserted = int(summary["learner/inserted"])
    print(f"\nbudget {budget}: inserted {inserted} while {minted} incarnations were minted")
    assert budget <= inserted <= budget + 2 * (64 + 64) + 64, inserted
