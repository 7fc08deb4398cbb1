"""Security end to end: TLS, passwords and the ACL from ``deploy/``, across two hosts.

The learner (``scenaug learner``, the zenoh router) runs in one network namespace
with a router config from ``deploy/``: the shipped ``secure-router.json5`` (shared
role accounts) or one written by ``scenaug secure-router`` (one account per
actor). Everyone else is in the other namespace and reaches it over a veth link
with the shipped ``secure-client.json5``: the real ``scenaug actor``, and probe
processes (``zenoh_probe.py``) holding the learner's, an actor's, the
evaluator's or the viewer's account, or none.

Each denial is shown beside the same operation from an account that may do it,
in the same run, so that every test fails if the ACL lets the denied one through.
Waits are deadlines on events; "it never arrived" is decided only after the
router has provably handled it (:meth:`SecureRun.settle`) and a later message
on the same path has arrived.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from typing import Any

import pytest

from scenaug.common.wire.messages import PolicyWeights

from .conftest import Processes
from .netns import linked_namespaces
from .zenoh_probe import digest
from .secure_run import (
    ACTOR_ID, CLIENT_ADDR, CODEC, FORGED_VERSION, SERVER_ADDR, Router, SecureRun, admit, forged_batch, forged_stats,
    forged_weights, fresh_identity, start_runs,
)  # fmt: skip

pytestmark = [
    pytest.mark.netns,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make test certificates"),
]

ROUTERS: tuple[Router, ...] = ("generated", "shipped")
OPEN_S = 2.0
"""How long each probe of the refusal test may take to open: the refused ones and the control alike."""


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[Router, SecureRun]]:
    """A secured learner per router config, both on the server host, shared by this module."""
    with linked_namespaces("sgsec", SERVER_ADDR, CLIENT_ADDR) as link, Processes() as procs:
        runs: dict[Router, SecureRun] = {}
        try:
            runs = start_runs(link, tmp_path_factory.mktemp("secure"), ROUTERS, procs)
            yield runs
        finally:
            for secure in runs.values():
                secure.close()


@pytest.fixture(params=ROUTERS)
def run(request: pytest.FixtureRequest, secured: dict[Router, SecureRun]) -> Iterator[SecureRun]:
    """The learner behind one router config; the test's probes end with the test."""
    secure = secured[request.param]
    try:
        yield secure
    finally:
        secure.close_probes()


def taken(run: SecureRun, ident: str) -> dict[str, Any]:
    """The learner's newest stats once they count transitions of ``ident``, else {}."""
    stats = run.learner_stats()
    return stats if f"learner/accepted/{ident}" in stats else {}


def test_no_or_wrong_credentials_are_refused(run: SecureRun) -> None:
    """No session opens without the right user, password and CA, and TLS only on the TLS port."""
    plain = run.endpoint.replace("tls/", "tcp/")
    refused = {
        "no credentials": run.probe(None, open_timeout_s=OPEN_S),
        "wrong password": run.probe("actor", "not-the-password", open_timeout_s=OPEN_S),
        "unknown user": run.probe("mallory", "anything", open_timeout_s=OPEN_S),
        "no CA to check the router": run.probe("actor", ca=False, open_timeout_s=OPEN_S),
        "plain tcp to the TLS port": run.probe("actor", ca=False, endpoint=plain, open_timeout_s=OPEN_S),
    }
    control = run.probe("actor", open_timeout_s=OPEN_S)  # the same probe, with the actor's own account
    assert control.outcome() == "opened"
    sub = control.subscribe(run.topics.all_stats)
    control.wait(lambda: control.samples(sub), 10, "the learner's stats over the link")
    outcomes = {name: probe.outcome() for name, probe in refused.items()}
    assert outcomes == {name: "refused" for name in refused}
    for probe in refused.values():
        assert probe.popen.wait(timeout=10) == 3  # it exits once refused


def test_an_actor_account_cannot_give_actors_forged_weights(run: SecureRun) -> None:
    """An actor's account can neither publish on ``policy`` nor answer ``policy/latest``;
    the real actor keeps the learner's v0 until the learner's account sends the same forgery."""
    t = run.topics
    intruder, evaluator, learner = run.probe("actor"), run.probe("evaluator"), run.probe("learner")
    replies = intruder.get(t.policy_latest)  # it may receive the weights, only not send them
    assert len(replies) == 1
    real, forged = CODEC.decode(replies[0], PolicyWeights), forged_weights(replies[0])
    intruder.queryable(t.policy_latest, forged)
    intruder.put(t.policy, forged)
    run.settle(intruder, "actor")
    for _ in range(3):  # every query is answered by the learner alone
        assert [CODEC.decode(r, PolicyWeights).learner_session for r in evaluator.get(t.policy_latest)] == [
            real.learner_session
        ]
    actor = run.start_actor()  # joins while the forged queryable stands: its only source of weights is a query
    loaded = run.wait(lambda: [s for s in run.stats_of("actor", ACTOR_ID) if s["actor/policy_version"] >= 0], 60,
                      "the real actor to load weights")[0]  # fmt: skip
    assert loaded["actor/policy_version"] == real.version
    intruder.put(t.policy, forged)  # now the actor's subscription surely stands
    settled = run.settle(intruder, "actor")
    later = run.wait(lambda: run.stats_of("actor", ACTOR_ID, settled)[1:2], 20, "two more actor stats")
    assert later[0]["actor/policy_version"] == real.version
    assert {s["actor/policy_version"] for s in run.stats_of("actor", ACTOR_ID)} == {real.version}
    assert actor.running()
    # The control: the same forgery from the learner's account is loaded.
    learner.put(t.policy, forged)
    run.wait(lambda: any(s["actor/policy_version"] == FORGED_VERSION for s in run.stats_of("actor", ACTOR_ID)),
             20, "the actor to load weights the learner's account sent")  # fmt: skip
    handle = learner.queryable(t.policy_latest, forged)
    run.wait(lambda: any(CODEC.decode(r, PolicyWeights).version == FORGED_VERSION
                         for r in evaluator.get(t.policy_latest)), 20, "the learner account's queryable to answer")  # fmt: skip
    learner.close_handle(handle)
    run.stop(actor)


@pytest.mark.parametrize("intruder_role", ["evaluator", "viewer"])
def test_only_an_actor_account_can_feed_the_learner(run: SecureRun, intruder_role: str) -> None:
    """A valid batch on ``transitions/a-0`` from the evaluator's or the viewer's account never
    reaches the learner; the next batch of that identity, from the actor's account, does.

    The intruder sends transitions 0-3 of a fresh incarnation, the actor's account
    transitions 4-5. The learner counts 2 accepted for it only if 0-3 never came (6 if they
    had: the router handled them first, see :meth:`SecureRun.settle`). Both are signed with
    the key the actor account's admission of that incarnation gave: only the ACL stops the first."""
    ident = fresh_identity()
    key = run.topics.transitions(ACTOR_ID)
    intruder, actor = run.probe(intruder_role), run.probe("actor")
    batch_key = admit(actor, run.topics, ident)
    intruder.put(key, forged_batch(ident, 0, 4, batch_key))
    run.settle(intruder, intruder_role)  # anything it sent is already in the learner's queue, ahead of what follows
    actor.put(key, forged_batch(ident, 4, 2, batch_key))
    after = run.wait(lambda: taken(run, str(ident)), 20, "the learner to take the actor account's batch")
    assert after[f"learner/accepted/{ident}"] == 2


def test_an_actor_account_can_neither_mint_identities_nor_starve_the_actor(run: SecureRun) -> None:
    """Issue 22 items 4 and 5 under the ACL: the actor account, on its own key, sends 40 batches
    of 40 fresh incarnations (no join) and holds 20 more tokens on ``alive/actor/a-0/*``
    beside the real actor: every minted batch is rejected (``identity``), and the real actor
    goes on sending. (This learner never trains, so it has no insert cap for unused windows to
    fill: the cap's case is tests/integration/test_admission.py; the bound here is CPU noise.)"""
    actor = run.start_actor()
    rate = lambda since: _sent_per_s(run.stats_of("actor", ACTOR_ID, since))  # noqa: E731
    run.wait(lambda: len(run.stats_of("actor", ACTOR_ID)) > 3 and run.stats_of("actor", ACTOR_ID)[-1].get("actor/sent", 0) > 0,
             90, "the real actor sending")  # fmt: skip
    t0 = time.monotonic()
    run.wait(lambda: time.monotonic() - t0 > 5 and len(run.stats_of("actor", ACTOR_ID, t0)) >= 4, 30, "5 s of stats")
    before = rate(t0)
    hostile = run.probe("actor")
    rejected0 = int(run.learner_stats().get("learner/rejected/identity", 0))
    for _ in range(20):
        hostile.token(run.topics.alive("actor", ACTOR_ID, fresh_identity().public.tag))
    for _ in range(40):
        hostile.put(run.topics.transitions(ACTOR_ID), forged_batch(fresh_identity(), 0, 64))
    run.wait(lambda: int(run.learner_stats().get("learner/rejected/identity", 0)) - rejected0 >= 40, 30,
             "40 minted batches rejected")  # fmt: skip
    t1 = time.monotonic()
    run.wait(lambda: time.monotonic() - t1 > 5 and len(run.stats_of("actor", ACTOR_ID, t1)) >= 4, 30, "5 s of stats")
    during = rate(t1)
    print(f"\nunder the ACL: real actor {before:.0f} rows/s before, {during:.0f} with 20 extra tokens and 40 minted incarnations")
    assert during >= 0.25 * before, (before, during)
    run.stop(actor)


def _sent_per_s(stats: list[dict[str, Any]]) -> float:
    if len(stats) < 2:
        return 0.0
    return (float(stats[-1]["actor/sent"]) - float(stats[0]["actor/sent"])) / max(1e-6, stats[-1]["at"] - stats[0]["at"])


def test_a_viewer_sees_the_stats_and_nothing_else(run: SecureRun) -> None:
    """The viewer receives every stats message and nothing else, and can publish,
    declare or query nothing; the same operations from the roles that may do them work."""
    t = run.topics
    viewer, evaluator, learner, actor = (run.probe(r) for r in ("viewer", "evaluator", "learner", "actor"))
    watch = run.probe("learner")  # may receive every key but the transitions' (a viewer's put would show here)
    every = watch.subscribe(f"{t.prefix}/**")
    alive = watch.watch(t.all_alive())
    keys = [t.control, t.policy, t.eval, t.all_transitions, f"{t.prefix}/**"]
    denied = {key: viewer.subscribe(key) for key in keys}
    viewer_alive = viewer.watch(t.all_alive())
    allowed = evaluator.subscribe(t.control)  # the same subscription from an account that may have it
    stats = viewer.subscribe(t.all_stats)  # declared last: once it delivers, the router has all the others
    seen = viewer.wait(lambda: viewer.samples(stats), 10, "stats on the viewer's subscription")[0].at
    evaluator.wait(lambda: len(evaluator.samples(allowed, seen)) >= 5, 10, "controls to the evaluator")
    assert {key: [s.key for s in viewer.samples(sub)] for key, sub in denied.items() if key != keys[-1]} == {
        key: [] for key in keys[:-1]
    }
    assert {s.key.split("/")[2] for s in viewer.samples(denied[keys[-1]])} <= {"stats"}
    assert viewer.alive(viewer_alive) == [] and watch.alive(alive)  # the learner's presence, seen by its account
    assert viewer.get(t.policy_latest) == [] and len(evaluator.get(t.policy_latest)) == 1

    real = learner.get(t.policy_latest)[0]
    attempts = {  # key -> (payload, the account that may put it)
        t.policy: (forged_weights(real), learner),
        t.control: (b"forged control", learner),
        t.eval: (b"forged eval", evaluator),
        t.stats("learner", "learner"): (forged_stats("learner", "learner", 1), learner),
        t.stats("actor", ACTOR_ID): (forged_stats("actor", ACTOR_ID, 2), actor),
    }
    token = t.alive("actor", ACTOR_ID, "viewer")
    for key, (payload, _) in attempts.items():
        viewer.put(key, payload)
    viewer.token(token)
    viewer.queryable(t.policy_latest, b"forged reply")
    settled = run.settle(viewer, "viewer")
    watch.wait(lambda: [s for s in watch.samples(every, settled) if "/stats/" in s.key], 10, "stats after the viewer's")
    assert not {digest(p) for p, _ in attempts.values()} & {s.digest for s in watch.samples(every)}
    assert (token, True) not in watch.alive(alive)
    assert all(r != b"forged reply" for r in evaluator.get(t.policy_latest))
    # The controls: each put and the token from the account that may send it arrive.
    for key, (payload, account) in attempts.items():
        account.put(key, payload)
    actor_token = t.alive("actor", ACTOR_ID, "probe")
    actor.token(actor_token)
    watch.wait(lambda: {digest(p) for p, _ in attempts.values()} <= {s.digest for s in watch.samples(every)},
               10, "every permitted put")  # fmt: skip
    watch.wait(lambda: (actor_token, True) in watch.alive(alive), 10, "the actor account's token")

