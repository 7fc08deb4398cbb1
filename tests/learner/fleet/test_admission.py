"""Admission, idle credit and batch keys, without zenoh (issue 22, items 4, 5 and 7).

The real :class:`Admissions`, :class:`CreditLedger` and :class:`Ingest` on real files;
tests/integration/test_admission.py drives the same with real processes and sessions.
"""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.config.sections import LimiterConfig
from scenaug.common.runs import Identity, PublicIdentity
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import TransitionBatch
from scenaug.learner.fleet.admission import LEAVE_GRACE_S, Admissions, Admitted, Refused
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.uniform import ReplayBuffer

CODEC = Codec(4, 2)


def admissions(tmp_path: Path, **limiter: float) -> Admissions:
    return Admissions(tmp_path / "incarnation_keys.json", LimiterConfig(**limiter), "r1")  # type: ignore[arg-type]


def admitted(adm: Admissions, who: PublicIdentity) -> bytes:
    adm.on_token(who, True)
    outcome = adm.admit(*who)
    assert isinstance(outcome, Admitted), outcome
    return outcome.key


def test_a_token_alone_is_not_admitted_and_each_incarnation_joins_once(tmp_path: Path) -> None:
    adm = admissions(tmp_path)
    who = PublicIdentity("a0", "t0")
    assert adm.admit("a0", "t0") == Refused("no liveliness token of incarnation tag t0 seen yet", True, quiet=True)
    key = admitted(adm, who)
    assert len(key) == 32 and adm.key_for(who) == key
    again = adm.admit("a0", "t0")
    assert isinstance(again, Refused) and not again.retry and "joined already" in again.text


def test_a_second_live_incarnation_of_an_id_is_refused_until_the_first_goes(tmp_path: Path) -> None:
    adm = admissions(tmp_path)
    first, second = PublicIdentity("a0", "t0"), PublicIdentity("a0", "t1")
    admitted(adm, first)
    adm.on_token(second, True)
    refused = adm.admit(*second)
    assert isinstance(refused, Refused) and refused.retry
    assert refused.text == "actor id 'a0' is already alive in run r1 (incarnation tag t0): start this actor with another --actor-id"
    adm.on_token(first, False)  # the zenoh lease ended the crashed process's token
    admitted(adm, second)
    new, forgotten = adm.take_changes()
    assert new == [first, second] and forgotten == [first]  # the id is the new incarnation's
    assert adm.key_for(first) is None


def test_batches_are_taken_shortly_after_the_token_goes_and_not_later(tmp_path: Path) -> None:
    adm = admissions(tmp_path)
    who = PublicIdentity("a0", "t0")
    key = admitted(adm, who)
    adm.on_token(who, False)
    assert adm.key_for(who) == key  # in flight when it stopped
    deadline = time.monotonic() + LEAVE_GRACE_S + 5
    while adm.key_for(who) is not None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    adm.on_token(who, True)  # back after an outage: still admitted
    assert adm.key_for(who) == key


def test_the_number_admitted_is_bounded_and_the_gone_are_forgotten(tmp_path: Path) -> None:
    adm = admissions(tmp_path, max_incarnations=3, forget_after_s=0.2)
    who = [PublicIdentity(f"a{i}", f"t{i}") for i in range(5)]
    for w in who[:3]:
        admitted(adm, w)
    adm.on_token(who[3], True)
    full = adm.admit(*who[3])
    assert isinstance(full, Refused) and full.retry and "limiter.max_incarnations" in full.text
    adm.on_token(who[0], False)
    admitted(adm, who[3])  # the gone one makes room
    assert adm.admitted() == set(who[1:4])
    adm.on_token(who[1], False)
    deadline = time.monotonic() + 5
    while who[1] in adm.admitted():
        assert time.monotonic() < deadline
        adm.take_changes()
        time.sleep(0.05)
    assert adm.admitted() == {who[2], who[3]}


def test_no_join_is_admitted_once_the_budget_is_spent(tmp_path: Path) -> None:
    adm = admissions(tmp_path)
    adm.budget_spent = True
    adm.on_token(PublicIdentity("a0", "t0"), True)
    refused = adm.admit("a0", "t0")
    assert isinstance(refused, Refused) and not refused.retry and "budget" in refused.text


def test_keys_are_private_and_survive_a_resume(tmp_path: Path) -> None:
    adm = admissions(tmp_path)
    who = PublicIdentity("a0", "t0")
    key = admitted(adm, who)
    path = tmp_path / "incarnation_keys.json"
    assert stat.S_IMODE(os.stat(path).st_mode) & 0o077 == 0
    resumed = admissions(tmp_path)
    resumed.restore()
    assert resumed.key_for(who) == key  # gone "just now" until its token is seen again
    resumed.on_token(who, True)
    assert resumed.key_for(who) == key


def test_credit_that_is_not_used_stops_counting_against_the_cap() -> None:
    """Item 5: 20 admitted incarnations that never send hold 20 windows; after idle_s they no
    longer keep the cap from granting to the one that sends."""
    ledger = CreditLedger(initial_window=64, chunk=64, idle_s=0.2)
    lim = RateLimiter(target_ratio=1.0, tolerance=500.0)
    lim.start()
    silent = [PublicIdentity(f"s{i}", f"t{i}") for i in range(20)]
    honest = PublicIdentity("a0", "h")
    for who in [*silent, honest]:
        ledger.join(who)
    ledger.on_received(honest, 0, 64)
    assert ledger.grant(lim)["h"] == 64  # 20 x 64 unused: the cap (500) admits nothing more
    deadline = time.monotonic() + 5
    while ledger.grant(lim)["h"] == 64:
        assert time.monotonic() < deadline
        ledger.on_received(honest, 0, 64)  # it keeps asking (a batch resent)
        time.sleep(0.05)
    assert ledger.outstanding() < 64 * 2


def batch(ident: Identity, first_seq: int, key: bytes | None, n: int = 4) -> bytes:
    b = TransitionBatch.build(
        actor_id=ident.actor_id, incarnation=ident.incarnation, batch_seq=0, first_seq=first_seq, config_fingerprint="fp",
        episode_id=np.zeros(n), step=np.arange(n), rho=np.ones(n), policy_version=np.full(n, -1),
        observation=np.zeros((n, 4)), action=np.zeros((n, 2)), reward=np.arange(n), next_observation=np.zeros((n, 4)),
        terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.ones(n),
    )  # fmt: skip
    return CODEC.encode(b.signed(key) if key is not None else b)


@pytest.mark.parametrize("tamper", ["unsigned", "other key", "rows changed", "sequence changed"])
def test_ingest_takes_only_admitted_live_incarnations_and_verified_batches(tmp_path: Path, tamper: str) -> None:
    """Item 4 and 7b: an unjoined incarnation is ``identity``; a batch whose mac does not verify
    under its incarnation's key is ``forged``, and the real batch is stored afterwards."""
    adm = admissions(tmp_path)
    ident = Identity("a0", "inc-1")
    key = admitted(adm, ident.public)
    ingest = Ingest(ReplayBuffer(4, 2, 64), CODEC, batch_key=adm.key_for)
    assert ingest.accept("a0", batch(Identity("a0", "inc-2"), 0, key)) is None
    real = batch(ident, 0, key)
    forged = {
        "unsigned": batch(ident, 0, None),
        "other key": batch(ident, 0, bytes(32)),
        "rows changed": real.replace(b"\x00\x00\x80\x3f", b"\x00\x00\x00\x40", 1),  # reward 1.0 -> 2.0
        "sequence changed": CODEC.encode(
            TransitionBatch(**{**CODEC.decode(real, TransitionBatch).__dict__, "first_seq": 1})  # type: ignore[arg-type]
        ),
    }[tamper]
    assert forged != real
    assert ingest.accept("a0", forged) is None
    assert ingest.accept("a0", real) is not None
    assert ingest.rejections.by_reason() == {"identity": 1, "forged": 1}
    ingest.forget(ident.public)
    assert ingest.identities == {} and ingest.forgotten.accepted == 4 and ingest.inserted == 4
