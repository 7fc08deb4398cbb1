"""The learner's config server: what it serves, and its verdict, log line and record per join.

The handlers are called as the transport calls them (key, payload bytes) with the real
codec; the zenoh round trip itself is tests/actors/test_config_client.py's and the
integration test's.
"""

from __future__ import annotations

import logging

import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.config.served import flat_values, refusal_line, served_config
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.messages import ConfigJoin, JoinVerdict, RunConfig
from scenaug.common.wire.topics import Topics
from scenaug.learner.fleet.config_server import ConfigServer

CFG = load_config("sac_saug", ["env.reward=dense"])
TOPICS = Topics("r1")
CODEC = Codec()


@pytest.fixture
def server() -> ConfigServer:
    return ConfigServer(CFG, TOPICS, CODEC, RejectionCounter())


def join(server: ConfigServer, sender: str, overrides: list[str], source: str = "sac_saug") -> JoinVerdict:
    request = ConfigJoin(source=source, values=flat_values(load_config("sac_saug", overrides)))
    reply = server.answer_join(TOPICS.config_join("actor", sender), CODEC.encode(request))
    assert reply is not None
    return CODEC.decode(reply, JoinVerdict)


def test_it_serves_the_run_config_with_its_fingerprint(server: ConfigServer) -> None:
    msg = CODEC.decode(server.answer_config(TOPICS.config), RunConfig)
    assert served_config(msg, "r1") == CFG and msg.fingerprint == server.fingerprint


def test_an_accepted_join_is_logged_once_and_recorded_with_its_overrides(
    server: ConfigServer, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, "scenaug.learner")
    verdict = join(server, "wide", ["env.reward=dense", "augment.max_scale=2.5"])
    assert verdict == JoinVerdict(accepted=True, fingerprint=server.fingerprint)
    assert server.joins() == {"actor/wide": {
        "config": "sac_saug", "accepted": True, "overrides": {"augment.max_scale": 2.5}, "ignored": [],
    }}  # fmt: skip
    [line] = [r.getMessage() for r in caplog.records if "wide" in r.getMessage()]
    assert line.startswith("actor wide: config accepted, its own (sac_saug)") and "augment.max_scale=2.5" in line


def test_a_refused_join_is_the_same_one_line_on_the_learner(
    server: ConfigServer, caplog: pytest.LogCaptureFixture
) -> None:
    verdict = join(server, "actor-3", [], source="")
    assert not verdict.accepted and verdict.differences == ('env.reward: "dense" (learner) vs "sparse" (actor-3)',)
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert [r.getMessage() for r in errors] == [refusal_line("actor", "actor-3", "r1", verdict.differences)]
    assert server.joins()["actor/actor-3"] == {"config": "learner", "accepted": False, "differences": list(verdict.differences)}


def test_a_garbled_join_request_is_a_counted_rejection_and_a_refusal(server: ConfigServer) -> None:
    reply = server.answer_join(TOPICS.config_join("actor", "a0"), b"\x93garbage")
    assert reply is not None
    verdict = CODEC.decode(reply, JoinVerdict)
    assert not verdict.accepted and verdict.differences[0].startswith("join request: garbage: not a msgpack message")
    assert server.rejections.counts == {("config/join/actor/a0", "garbage"): 1}
    bad_key = ConfigJoin(source="", values={**flat_values(CFG), "env.rewrd": "dense"})
    verdict = CODEC.decode(server.answer_join(TOPICS.config_join("actor", "a0"), CODEC.encode(bad_key)) or b"", JoinVerdict)
    assert not verdict.accepted and "env.rewrd" in verdict.differences[0]


def test_a_key_that_names_nobody_gets_no_answer(server: ConfigServer) -> None:
    request = CODEC.encode(ConfigJoin(source="", values=flat_values(CFG)))
    assert server.answer_join("scenaug/r1/config/join/*/*", request) is None
    assert server.answer_join("scenaug/r1/config/join/robot/a0", request) is None
    assert server.joins() == {}
