"""The joining side of the served config against hostile or absent learners, over real zenoh.

A router session in the test answers ``config`` and ``config/join/*/*`` as a learner
would, or as a broken or hostile one would; :func:`join_run` runs in a real client
session exactly as the actor's body calls it. (The real learner's side is
tests/learner/fleet/test_config_server.py; both together, in real processes,
tests/integration/test_served_config.py.)
"""

from __future__ import annotations

import argparse
import re
import socket
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from scenaug.actors.config_client import LearnerQueries, join_run
from scenaug.actors.evaluation.evaluator import add_arguments as add_evaluator_arguments
from scenaug.actors.service import add_arguments
from scenaug.common.config.sections import load_config
from scenaug.common.errors import ConfigError
from scenaug.common.monitor.recording import Monitor
from scenaug.common.config.cli_options import config_from_args
from scenaug.common.runs import RunPaths
from scenaug.common.config.served import run_config_message
from scenaug.common.shell import RoleContext
from scenaug.common.transport import TransportError
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import JoinVerdict, RunConfig
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])

RUN = "g"
TOPICS = Topics(RUN)
CODEC = Codec()
LEARNER_CFG = load_config("sac_saug", ["env.reward=dense"])
SERVED = run_config_message(LEARNER_CFG)


@pytest.fixture
def link() -> Iterator[tuple[ZenohTransport, ZenohTransport, str]]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with ZenohTransport.open("router", [ep]) as router:
        with ZenohTransport.open("client", connect=[ep], connect_timeout_s=10) as client:
            yield router, client, ep


def context(
    client: ZenohTransport, ep: str, tmp_path: Path, *flags: str, role: Role = Role.ACTOR
) -> tuple[RoleContext, argparse.Namespace]:
    """What the role's body gets: its parsed command line and the shell's context."""
    parser = argparse.ArgumentParser()
    (add_arguments if role is Role.ACTOR else add_evaluator_arguments)(parser)
    ident = ["--actor-id", "a0"] if role is Role.ACTOR else []
    args = parser.parse_args([*ident, "--run-id", RUN, "--run-dir", str(tmp_path), "--connect", ep, *flags])
    ctx = RoleContext(config_from_args(args), RunPaths(tmp_path, RUN), threading.Event(), Monitor.off(), client)
    return ctx, args


def serve(router: ZenohTransport, config: bytes, verdict: Callable[[bytes], bytes] | None = None) -> list[str]:
    """Answer ``config`` with ``config`` and joins with ``verdict(request)``; returns the join keys asked."""
    requests: list[str] = []
    router.declare_queryable(TOPICS.config, lambda _k: config)

    def on_join(key: str, payload: bytes) -> bytes | None:
        requests.append(key)
        return verdict(payload) if verdict else None

    router.answer_requests(TOPICS.all_config_joins, on_join)
    return requests


ACCEPT = CODEC.encode(JoinVerdict(accepted=True, fingerprint=SERVED.fingerprint))


def test_with_no_config_it_runs_the_learners_config_with_its_own_flags(link, tmp_path: Path) -> None:
    router, client, ep = link
    requests = serve(router, CODEC.encode(SERVED), lambda _p: ACCEPT)
    ctx, args = context(client, ep, tmp_path, "--worlds", "3")
    cfg = join_run(ctx, args, Role.ACTOR, "a0")
    assert cfg is not None and cfg.env.reward == "dense" and cfg.runtime.worlds_per_actor == 3
    assert cfg.runtime.connect == ep
    assert requests == [TOPICS.config_join("actor", "a0")]


def test_the_evaluator_joins_the_same_way_under_its_own_key(link, tmp_path: Path) -> None:
    router, client, ep = link
    requests = serve(router, CODEC.encode(SERVED), lambda _p: ACCEPT)
    ctx, args = context(client, ep, tmp_path, "--set", "validation.tasks=4", role=Role.EVALUATOR)
    with pytest.raises(ConfigError, match=r"validation.tasks: 16 \(learner\) vs 4 \(evaluator\)"):
        join_run(ctx, args, Role.EVALUATOR, "evaluator")  # the learner stand-in accepts; its own check refuses
    ctx, args = context(client, ep, tmp_path, role=Role.EVALUATOR)
    cfg = join_run(ctx, args, Role.EVALUATOR, "evaluator")
    assert cfg is not None and cfg.env.reward == "dense"
    assert requests == [TOPICS.config_join("evaluator", "evaluator")] * 2


@pytest.mark.parametrize(
    ("reply", "match"),
    [
        (b"\x93not a config", r"^the config served for run g: not a valid RunConfig \(garbage: not a msgpack message"),
        (ACCEPT, r"^the config served for run g: not a valid RunConfig \(type: expected RunConfig, got JoinVerdict\)$"),
        (CODEC.encode(RunConfig(fingerprint="0123456789abcdef", values=SERVED.values)),
         r"^the config served for run g: fingerprint '0123456789abcdef' is not its config's"),
        (CODEC.encode(RunConfig(fingerprint=SERVED.fingerprint, values={**SERVED.values, "env.lidar": 3})),
         r"^the config served for run g: .*env.lidar"),
    ],
)  # fmt: skip
def test_a_garbled_or_forged_config_reply_is_one_line_and_nothing_joins(
    link, tmp_path: Path, reply: bytes, match: str
) -> None:
    router, client, ep = link
    requests = serve(router, reply, lambda _p: ACCEPT)
    ctx, args = context(client, ep, tmp_path)
    with pytest.raises(ConfigError, match=match) as info:
        join_run(ctx, args, Role.ACTOR, "a0")
    assert "\n" not in str(info.value)
    assert requests == []  # it never asked to join on it


def test_a_refusal_is_the_one_line_it_stops_with(link, tmp_path: Path) -> None:
    router, client, ep = link
    text = 'env.reward: "dense" (learner) vs "sparse" (a0)'
    serve(router, CODEC.encode(SERVED), lambda _p: CODEC.encode(
        JoinVerdict(accepted=False, fingerprint=SERVED.fingerprint, differences=(text,))))  # fmt: skip
    ctx, args = context(client, ep, tmp_path, "--config", "sac_saug")
    with pytest.raises(ConfigError, match=f"^actor a0 refused by the learner of run g: .*{re.escape(text)}; start it with only"):
        join_run(ctx, args, Role.ACTOR, "a0")


def test_a_verdict_for_another_fingerprint_is_refused(link, tmp_path: Path) -> None:
    router, client, ep = link
    serve(router, CODEC.encode(SERVED), lambda _p: CODEC.encode(JoinVerdict(accepted=True, fingerprint="ffff")))
    ctx, args = context(client, ep, tmp_path)
    with pytest.raises(ConfigError, match="fingerprint 'ffff' is not its served config's"):
        join_run(ctx, args, Role.ACTOR, "a0")


def test_the_wait_for_a_learner_is_said_and_ends_on_stop_or_timeout(link) -> None:
    _router, client, ep = link
    stop = threading.Event()
    said: list[str] = []

    def say(line: str) -> None:
        said.append(line)
        stop.set()  # Ctrl-C after the first reminder

    assert LearnerQueries(client, TOPICS, ep, stop, say=say).ask(TOPICS.config, None, "to serve its config") is None
    assert said == [f"waiting for the learner of run g at {ep} to serve its config; Ctrl-C stops"]
    with pytest.raises(TransportError, match=f"^no learner of run g answered at {ep} within 0.3 s"):
        LearnerQueries(client, TOPICS, ep, threading.Event(), timeout_s=0.3, say=said.append).ask(TOPICS.config, None, "")
