"""Identities at and past their limits (issue 22 item 3): every one that enters is bounded,
and no identity, accepted now or stored by an older learner, makes an invalid stats key.
The real-process reproductions are tests/integration/test_long_ids.py."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.config.sections import LimiterConfig
from scenaug.common.errors import ConfigError
from scenaug.common.config.cli_options import check_id_flags
from scenaug.common.runs import Identity
from scenaug.common.wire.messages import (
    MAX_ID_BYTES,
    MAX_ID_CHARS,
    MAX_INCARNATION_CHARS,
    MAX_METRIC_NAME_CHARS,
    Stats,
    TransitionBatch,
    metric_name,
)
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.topics import Topics
from scenaug.learner.fleet.admission import Admissions
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.fleet.roster import Fleet
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.replay.uniform import ReplayBuffer
from scenaug.learner.summary import accepted_key
from scenaug.learner.service import LoopGuard

OBS, ACT = 34, 2
CODEC = Codec(OBS, ACT)


def payload(actor: str, inc: str, n: int = 4) -> bytes:
    """A batch with this header, built without the sender-side checks (the receiver's are tested)."""
    columns = TransitionBatch.build(
        actor_id="a", incarnation="i", batch_seq=0, first_seq=0, episode_id=np.zeros(n), step=np.arange(n),
        rho=np.ones(n), policy_version=np.zeros(n), observation=np.zeros((n, OBS)), action=np.zeros((n, ACT)),
        reward=np.zeros(n), next_observation=np.zeros((n, OBS)), terminal=np.zeros(n, bool),
        truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="fp",
    )  # fmt: skip
    return CODEC.encode(TransitionBatch.trusted(columns, actor_id=actor, incarnation=inc, batch_seq=0, first_seq=0,
                                                config_fingerprint="fp"))  # fmt: skip


def ingest() -> Ingest:
    return Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), CODEC)


LONGEST = [
    ("a" * MAX_ID_CHARS, "i" * MAX_INCARNATION_CHARS),
    ("中" * (MAX_ID_BYTES // 3), "é" * MAX_INCARNATION_CHARS),
    ("lab:" + "x" * (MAX_ID_CHARS - 4), "3f2a1-00aa11bb22cc33dd"),  # the shape of new_incarnation(), fixed: xdist workers must collect the same ids
]


@pytest.mark.parametrize(("actor", "inc"), LONGEST)
def test_stats_keys_are_valid_for_identities_at_the_longest_ids(actor: str, inc: str) -> None:
    ing = ingest()
    assert ing.accept(actor, payload(actor, inc)) is not None, ing.rejections.counts
    metrics: dict[str, float | int | str | bool] = {accepted_key(i): n for i, n in ing.accepted_by_identity().items()}
    assert list(metrics) == [f"learner/accepted/{actor}:{inc}"]  # whole, as the tests and benches read it
    decoded = CODEC.decode(CODEC.encode(Stats(role="learner", sender_id="learner", metrics=metrics)), Stats)
    assert decoded.metrics == metrics


def test_identities_an_older_learner_stored_get_a_stable_short_key() -> None:
    """The old code took identities up to 128 + 128 characters (and kept them in its state)."""
    old = [Identity("o" * MAX_ID_CHARS, "i" * MAX_ID_CHARS), Identity("o" * MAX_ID_CHARS, "i" * (MAX_ID_CHARS - 1) + "j"),
           Identity("x" * 5000, "y")]  # fmt: skip
    keys = [accepted_key(str(ident)) for ident in old]
    assert all(len(k) == MAX_METRIC_NAME_CHARS and k.startswith(f"learner/accepted/{i.actor_id[:20]}")
               for k, i in zip(keys, old))  # fmt: skip
    assert len(set(keys)) == 3 and keys == [accepted_key(str(ident)) for ident in old]  # distinct and stable
    Stats(role="learner", sender_id="learner", metrics=dict.fromkeys(keys, 1))
    assert metric_name("learner/updates") == "learner/updates"


@pytest.mark.parametrize(
    ("actor", "inc"),
    [
        ("a0", "i" * (MAX_INCARNATION_CHARS + 1)),  # the reported 120-character incarnation is past it too
        ("a0", "i" * 120),
        ("a0", "has space"),
        ("a0", "tab\tin"),
        ("a" * (MAX_ID_CHARS + 1), "i1"),
        ("中" * (MAX_ID_BYTES // 3 + 1), "i1"),
    ],
)
def test_a_batch_past_the_identity_limits_is_rejected_and_counted_as_value(actor: str, inc: str) -> None:
    ing = ingest()
    assert ing.accept(actor, payload(actor, inc)) is None
    assert ing.rejections.by_reason() == {"value": 1} and ing.inserted == 0 and not ing.identities


def test_id_flags_are_refused_with_one_line_naming_the_flag_and_the_limit() -> None:
    for attr, flag in (("actor_id", "--actor-id"), ("run_id", "--run-id")):
        with pytest.raises(ConfigError, match=f"^{flag} '.*longer than {MAX_ID_CHARS} characters") as err:
            check_id_flags(argparse.Namespace(**{attr: "z" * (MAX_ID_CHARS + 1)}))
        assert "\n" not in str(err.value)
    check_id_flags(argparse.Namespace(actor_id="a" * MAX_ID_CHARS, run_id=""))  # an empty run id: a fresh one


def test_liveliness_tokens_with_an_invalid_id_or_tag_are_ignored_once(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A tag past the limit would have become a Control.credit key that no Control may carry."""
    topics = Topics("r")
    fleet = Fleet(CreditLedger(), tmp_path / "reserved.json", topics, None, Admissions(tmp_path / "keys.json", LimiterConfig(), "r"))
    join = fleet.on_token(True)
    with caplog.at_level(logging.WARNING, "scenaug.learner"):
        join(f"scenaug/r/alive/actor/a0/{'t' * (MAX_ID_CHARS + 1)}")
        join(f"scenaug/r/alive/actor/{'a' * (MAX_ID_CHARS + 1)}/t1")
    assert fleet.actors_alive == 0 and len([r for r in caplog.records if "ignored liveliness token" in r.message]) == 1
    join(topics.alive("actor", "a0", "t1"))
    fleet.apply_events()
    assert fleet.actors_alive == 1


def test_a_failing_loop_step_is_logged_once_and_the_loop_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    guard, calls = LoopGuard(), []

    def step() -> None:
        calls.append(1)
        if len(calls) <= 3:
            raise ConfigError("metrics key: must be 1..128 characters")

    with caplog.at_level(logging.INFO, "scenaug.learner"):
        results = [guard.run("learner stats", step) for _ in range(5)]
    assert results == [False, False, False, True, True] and len(calls) == 5
    lines = [r.getMessage() for r in caplog.records]
    assert len([line for line in lines if "learner stats failed" in line]) == 1, lines
    assert "\n" not in lines[0] and "ConfigError" in lines[0] and "the learner goes on" in lines[0]
    assert "learner stats works again" in lines
