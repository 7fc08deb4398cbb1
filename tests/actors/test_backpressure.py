"""The hold bound (actors/backpressure.py) against a real blocked sink and real encodings."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from scenaug.actors.backpressure import hold_bound, row_bytes
from scenaug.actors.sink import TransitionSink
from scenaug.actors.weights import ControlState
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import load_config
from scenaug.common.runs import Identity, config_fingerprint, new_incarnation
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.messages import TransitionBatch
from scenaug.common.wire.topics import Topics

WAIT_S = 10.0


def columns(n: int, obs_dim: int) -> TransitionColumns:
    rng = np.random.default_rng(n)
    return TransitionColumns.of(
        episode_id=np.arange(n), step=np.arange(n), rho=np.ones(n), policy_version=np.full(n, 7),
        observation=rng.random((n, obs_dim)), action=rng.random((n, 2)), reward=rng.random(n),
        next_observation=rng.random((n, obs_dim)), terminal=np.zeros(n, bool), truncated=np.zeros(n, bool),
        controller=np.zeros(n, np.int32),
    )  # fmt: skip


@pytest.fixture
def client() -> Iterator[ZenohTransport]:
    """A client of a router that holds no learner token: nobody grants credit."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with ZenohTransport.open("router", listen=[endpoint]):
        with ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=WAIT_S) as c:
            yield c


@pytest.mark.parametrize("batch, worlds", [(4, 3), (32, 1), (8, 8)])
def test_a_blocked_sink_holds_at_most_the_queued_bound(client: ZenohTransport, batch: int, worlds: int) -> None:
    cfg = load_config("sac_saug", [f"runtime.transition_batch={batch}", f"runtime.worlds_per_actor={worlds}"])
    bound = hold_bound(cfg)
    dim = ObsLayout.from_env(cfg.env).dim
    topics, codec, identity, stop = Topics("bound"), Codec(dim, 2), Identity("a0", new_incarnation()), threading.Event()
    with ControlState(client, topics, codec, identity, cfg.limiter.credit_batch, "fp") as control:
        sink = TransitionSink(client, topics, codec, control, identity, bytes(32), "fp", batch, stop)

        def act() -> None:  # the acting loop: one step of W rows per add, until told to stop
            while not stop.is_set():
                sink.add(columns(worlds, dim), "")

        actor = threading.Thread(target=act)
        actor.start()
        deadline = time.monotonic() + WAIT_S
        while sink.pending < batch:  # no learner: the first full batch blocks it
            assert time.monotonic() < deadline, "the sink never held a full batch"
            time.sleep(0.01)
        held = sink.pending
        time.sleep(0.3)  # blocked means nothing more is taken in meanwhile
        assert sink.pending == held
        stop.set()
        actor.join(WAIT_S)
    # The smallest multiple of W that reaches B: at most B + W - 1 (tight for B=4, W=3).
    assert held == -(-batch // worlds) * worlds <= bound.queued_rows == batch + worlds - 1
    assert sink.sent == 0


@pytest.mark.parametrize("actor_id, n", [("actor-0", 1), ("actor-0", 32), ("a-rather-long-actor-name-07", 32)])
def test_real_batches_encode_within_the_bytes_per_row_and_message(actor_id: str, n: int) -> None:
    cfg = load_config("sac_saug")
    dim = ObsLayout.from_env(cfg.env).dim
    bound = hold_bound(cfg, actor_id)
    batch = TransitionBatch.trusted(
        columns(n, dim), actor_id=actor_id, incarnation=new_incarnation(), batch_seq=123456, first_seq=9_000_000,
        policy_generation="ab12cd34", config_fingerprint=config_fingerprint(cfg),
    )  # fmt: skip
    size = len(Codec(dim, 2).encode(batch))
    assert size <= bound.message_bytes + n * bound.row_bytes
    assert size >= n * bound.row_bytes  # the rows are all there: the bound is not loose by a factor
    assert bound.row_bytes == row_bytes(dim) == sum(a.nbytes for a in columns(1, dim).column_dict().values())
