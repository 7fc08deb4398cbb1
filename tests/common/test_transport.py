"""Transport: zenoh sessions on loopback (free ports, no scouting) and the in-process bus."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from scenaug.common.errors import ConfigError
from scenaug.common.transport import Subscription, Transport, TransportError
from scenaug.common.transport.zenoh import ZenohTransport, make_zenoh_config

WAIT_S = 10.0
"""Upper bound of every wait; the waits end on events, usually within milliseconds."""
DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "launch" / "zenoh"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def sessions() -> Iterator[list[Transport]]:
    """Everything opened in a test goes here and is closed in teardown, newest first."""
    opened: list[Transport] = []
    yield opened
    for transport in reversed(opened):
        transport.close()


@pytest.fixture
def router(endpoint: str, sessions: list[Transport]) -> ZenohTransport:
    transport = ZenohTransport.open("router", listen=[endpoint])
    sessions.append(transport)
    return transport


@pytest.fixture
def client(router: ZenohTransport, endpoint: str, sessions: list[Transport]) -> ZenohTransport:
    transport = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=WAIT_S)
    sessions.append(transport)
    return transport


def until_received(send: Callable[[], None], sub: Subscription, probe: bytes = b"probe") -> None:
    """Send a probe until the subscriber sees one: declarations have then propagated."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        send()
        item = sub.recv(timeout_s=0.05)
        while item is not None:
            if item.payload == probe:
                return
            item = sub.recv(timeout_s=0.0)
    raise AssertionError("subscriber never received the probe")


def drain_probes(sub: Subscription, n: int) -> list[bytes]:
    out: list[bytes] = []
    while len(out) < n:
        item = sub.recv(timeout_s=WAIT_S)
        assert item is not None, f"only {len(out)} of {n} arrived"
        if item.payload != b"probe":
            out.append(item.payload)
    return out


# ---- config ------------------------------------------------------------------------------


def test_config_layers_file_then_fields_then_overrides(tmp_path: Path) -> None:
    conf = make_zenoh_config(
        "client",
        connect=["tcp/127.0.0.1:1"],
        config_file=str(DEPLOY / "client.json5"),
        overrides=[
            # connect/retry is one opaque object in zenoh 1.10: it is replaced whole.
            "connect/retry:{period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2}",
            'transport/auth/usrpwd/user:"actor"',
        ],
    )
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]  # field beats file
    assert json.loads(conf.get_json("connect/timeout_ms")) == -1  # from the file
    assert json.loads(conf.get_json("connect/retry"))["period_max_ms"] == 500  # override beats file
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == "actor"
    bare = make_zenoh_config("client", connect=["tcp/127.0.0.1:1"])
    assert json.loads(bare.get_json("scouting/multicast/enabled")) is False
    assert json.loads(bare.get_json("connect/timeout_ms")) == -1
    assert json.loads(bare.get_json("connect/retry"))["period_init_ms"] == 200


@pytest.mark.parametrize("override", ["no-colon", "mode:[[[", "no/such/key:1"])
def test_bad_override_names_itself(override: str) -> None:
    with pytest.raises(ConfigError, match="zenoh"):
        make_zenoh_config("peer", overrides=[override])


def test_all_shipped_configs_parse() -> None:
    for path in DEPLOY.glob("*.json5"):
        make_zenoh_config("router" if "router" in path.name or "zenohd" in path.name else "client",
                          config_file=str(path))  # fmt: skip


# ---- zenoh pub/sub, query, liveliness -----------------------------------------------------


def test_pub_sub_in_order_without_loss(router: ZenohTransport, client: ZenohTransport) -> None:
    with router.subscribe("scenaug/t/transitions/*", capacity=8) as sub:
        pub = client.declare_publisher("scenaug/t/transitions/a0")
        until_received(lambda: pub.put(b"probe"), sub)
        for i in range(500):
            pub.put(i.to_bytes(4, "little") * 256)  # 1 KB each, 60x the FIFO capacity
        got = drain_probes(sub, 500)
    assert [int.from_bytes(p[:4], "little") for p in got] == list(range(500))


def test_callback_subscriber_slow_consumer_loses_nothing(
    router: ZenohTransport, client: ZenohTransport
) -> None:
    received: list[bytes] = []
    release, done = threading.Event(), threading.Event()

    def slow(key: str, payload: bytes) -> None:
        release.wait(WAIT_S)  # hold the first sample until the publisher has queued many
        if payload != b"probe":
            received.append(payload)
            if len(received) == 300:
                done.set()

    with router.subscribe("k/**", slow, capacity=2):
        probe_sub = router.subscribe("k/**")
        until_received(lambda: client.publish("k/x", b"probe"), probe_sub)
        probe_sub.close()
        sender = threading.Thread(target=lambda: [client.publish("k/x", bytes([i % 256]) * 2048) for i in range(300)])
        sender.start()
        release.set()
        assert done.wait(WAIT_S)
        sender.join(WAIT_S)
    assert [p[0] for p in received] == [i % 256 for i in range(300)]


def test_queryable_answers_latest(router: ZenohTransport, client: ZenohTransport) -> None:
    latest = {"payload": b"v1"}
    router.declare_queryable("scenaug/t/policy/latest", lambda _key: latest["payload"])
    deadline = time.monotonic() + WAIT_S
    replies: list[bytes] = []
    while not replies and time.monotonic() < deadline:
        replies = client.get("scenaug/t/policy/latest", timeout_s=1.0)
    assert replies == [b"v1"]
    latest["payload"] = b"v2"
    assert client.get("scenaug/t/policy/latest", timeout_s=1.0) == [b"v2"]
    router.declare_queryable("scenaug/t/silent", lambda _key: None)
    assert client.get("scenaug/t/silent", timeout_s=0.5) == []


def test_a_request_queryable_gets_the_payload_and_answers_on_the_querys_key(
    router: ZenohTransport, client: ZenohTransport
) -> None:
    seen: list[tuple[str, bytes]] = []

    def answer(key: str, payload: bytes) -> bytes | None:
        seen.append((key, payload))
        return None if payload == b"quiet" else key.encode() + b"|" + payload

    router.answer_requests("scenaug/t/config/join/*/*", answer)
    deadline = time.monotonic() + WAIT_S
    replies: list[bytes] = []
    while not replies and time.monotonic() < deadline:
        replies = client.get("scenaug/t/config/join/actor/a3", timeout_s=1.0, payload=b"request")
    assert replies == [b"scenaug/t/config/join/actor/a3|request"]
    assert client.get("scenaug/t/config/join/actor/a4", timeout_s=1.0) == [b"scenaug/t/config/join/actor/a4|"]
    assert client.get("scenaug/t/config/join/actor/a5", timeout_s=0.5, payload=b"quiet") == []
    assert seen[-2:] == [("scenaug/t/config/join/actor/a4", b""), ("scenaug/t/config/join/actor/a5", b"quiet")]


def test_liveliness_history_and_clean_leave(router: ZenohTransport, client: ZenohTransport) -> None:
    token = client.liveliness_token("scenaug/t/alive/actor/a0")
    joined, left = threading.Event(), threading.Event()
    router.watch_liveliness("scenaug/t/alive/**", lambda k: joined.set(), lambda k: left.set())
    assert joined.wait(WAIT_S), "a token declared before the watcher is reported (history)"
    token.close()
    assert left.wait(WAIT_S)


CHILD = textwrap.dedent(
    """
    import sys
    from scenaug.common.transport.zenoh import ZenohTransport
    t = ZenohTransport.open("client", connect=[sys.argv[1]], connect_timeout_s=10)
    t.liveliness_token("scenaug/t/alive/actor/child")
    print("ready", flush=True)
    sys.stdin.read()
    """
)


def test_sigkilled_peer_leaves_within_two_seconds(router: ZenohTransport, endpoint: str) -> None:
    joined, left = threading.Event(), threading.Event()
    router.watch_liveliness("scenaug/t/alive/actor/*", lambda k: joined.set(), lambda k: left.set())
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, endpoint], stdin=subprocess.PIPE, stdout=subprocess.PIPE
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == b"ready"
        assert joined.wait(WAIT_S)
        child.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        assert left.wait(2.0), "leave not reported within 2 s of SIGKILL"
        print(f"leave reported {time.monotonic() - t0:.3f} s after SIGKILL")
    finally:
        child.kill()
        child.wait(WAIT_S)


def test_client_started_before_router_connects_when_it_comes_up(
    endpoint: str, sessions: list[Transport]
) -> None:
    opened = threading.Event()
    box: list[ZenohTransport] = []

    def open_client() -> None:
        box.append(ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=WAIT_S + 5))
        opened.set()

    opener = threading.Thread(target=open_client, daemon=True)
    opener.start()
    assert not opened.wait(0.5), "client open returned although no router is up"
    router = ZenohTransport.open("router", listen=[endpoint])
    sessions.append(router)
    assert opened.wait(WAIT_S), "client never connected to the late router"
    sessions.append(box[0])
    with router.subscribe("k") as sub:
        until_received(lambda: box[0].publish("k", b"probe"), sub)


def test_client_reconnects_after_router_restart(endpoint: str, sessions: list[Transport]) -> None:
    router = ZenohTransport.open("router", listen=[endpoint])
    client = ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=WAIT_S)
    sessions.append(client)
    client_sub = client.subscribe("down/**")  # declared once, must survive the restart
    with router.subscribe("up") as sub:
        until_received(lambda: client.publish("up", b"probe"), sub)
    router.close()
    router = ZenohTransport.open("router", listen=[endpoint])
    sessions.append(router)
    with router.subscribe("up") as sub:
        until_received(lambda: client.publish("up", b"probe"), sub)  # client -> new router
    until_received(lambda: router.publish("down/x", b"probe"), client_sub)  # new router -> client


def test_open_fails_with_transport_error_when_no_router(endpoint: str) -> None:
    with pytest.raises(TransportError, match="failed to open"):
        ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=0.3)


# ---- in-process transport ----------------------------------------------------------------
