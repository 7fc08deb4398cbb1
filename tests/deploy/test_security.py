"""The shipped secure configs: passwords, TLS and the access-control policy, on loopback.

Real zenoh sessions in this process: a router built from
``deploy/zenoh/secure-router.json5`` and clients from ``secure-client.json5``,
with endpoints, the password file and certificate paths overridden per test.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from scenaug.common.topics import Topics
from scenaug.common.transport import Subscription, TransportError
from scenaug.common.transport.zenoh import ZenohTransport

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
ROUTER_CONF = str(DEPLOY / "secure-router.json5")
CLIENT_CONF = str(DEPLOY / "secure-client.json5")
WAIT_S = 10.0
PASSWORDS = {"learner": "pw-learner-1", "actor": "pw-actor-1", "evaluator": "pw-eval-1"}
TOPICS = Topics("sec")
NO_TLS = "transport/link/tls:{}"  # drop the certificate paths for the tcp/ tests


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def credentials(tmp_path: Path) -> Path:
    path = tmp_path / "credentials.txt"
    path.write_text("".join(f"{user}:{pw}\n" for user, pw in PASSWORDS.items()))
    return path


@pytest.fixture
def opened() -> Iterator[list[ZenohTransport]]:
    sessions: list[ZenohTransport] = []
    yield sessions
    for session in reversed(sessions):
        session.close()


@pytest.fixture
def secure_router(credentials: Path, opened: list[ZenohTransport]) -> str:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    overrides = [f'transport/auth/usrpwd/dictionary_file:"{credentials}"', NO_TLS]
    opened.append(ZenohTransport.open("router", [endpoint], [], ROUTER_CONF, overrides))
    return endpoint


def open_client(
    endpoint: str, user: str, password: str, opened: list[ZenohTransport], *extra: str,
    timeout_s: float = 3.0,
) -> ZenohTransport:
    """A client session; a refused one raises TransportError after ``timeout_s`` of retries."""
    overrides = [f'transport/auth/usrpwd/user:"{user}"', f'transport/auth/usrpwd/password:"{password}"']
    transport = ZenohTransport.open(
        "client", [], [endpoint], CLIENT_CONF, [*overrides, *(extra or (NO_TLS,))],
        connect_timeout_s=timeout_s,
    )  # fmt: skip
    opened.append(transport)
    return transport


def make_certificates(directory: Path) -> tuple[Path, Path, Path]:
    """A throwaway CA and a router certificate it signed (the recipe of deploy/README.md).

    A bare self-signed certificate is refused by zenoh's TLS stack (rustls)
    because it is a CA certificate used as an end-entity one.
    """
    ca_key, ca, key, csr, cert = (directory / n for n in ("ca.key", "ca.crt", "router.key", "router.csr", "router.crt"))
    ext = directory / "router.ext"
    ext.write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n"
    )
    commands = [
        ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-keyout", ca_key,
         "-out", ca, "-subj", "/CN=scenaug test CA"],
        ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", "/CN=localhost"],
        ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-days", "1",
         "-out", cert, "-extfile", ext],
    ]  # fmt: skip
    for args in commands:
        subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, timeout=60)
    return ca, key, cert


def wait_for(sub: Subscription, payload: bytes, send: Callable[[], None] | None = None) -> list[bytes]:
    """Everything received up to and including ``payload`` (re-sending it while waiting)."""
    seen: list[bytes] = []
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if send is not None:
            send()
        item = sub.recv(timeout_s=0.05)
        while item is not None:
            seen.append(item.payload)
            if item.payload == payload:
                return seen
            item = sub.recv(timeout_s=0.0)
    raise AssertionError(f"{payload!r} never arrived; got {seen}")


def test_wrong_password_is_refused(secure_router: str, opened: list[ZenohTransport]) -> None:
    t0 = time.monotonic()
    with pytest.raises(TransportError, match="failed to open"):
        open_client(secure_router, "actor", "not-the-password", opened, timeout_s=1.0)
    assert time.monotonic() - t0 < WAIT_S
    with pytest.raises(TransportError, match="failed to open"):
        open_client(secure_router, "nobody", "x", opened, timeout_s=1.0)


def test_right_password_delivers(secure_router: str, opened: list[ZenohTransport]) -> None:
    evaluator = open_client(secure_router, "evaluator", PASSWORDS["evaluator"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    with evaluator.subscribe(TOPICS.everything) as sub:
        key = TOPICS.transitions("a0")
        wait_for(sub, b"batch", lambda: actor.publish(key, b"batch"))


def test_acl_only_the_learner_publishes_weights(secure_router: str, opened: list[ZenohTransport]) -> None:
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    watcher = open_client(secure_router, "evaluator", PASSWORDS["evaluator"], opened)
    with watcher.subscribe(TOPICS.everything, capacity=1024) as sub:
        # Declarations have propagated once an allowed put from the actor arrives.
        wait_for(sub, b"ready", lambda: actor.publish(TOPICS.stats("actor", "a0"), b"ready"))
        # Denied, then a positive control on an allowed key from the same session:
        # one subscriber, one source, so the control arriving means the denied put
        # would have arrived before it had the router forwarded it.
        actor.publish(TOPICS.policy, b"forged weights")
        actor.publish(TOPICS.transitions("a0"), b"control")
        seen = wait_for(sub, b"control")
        assert b"forged weights" not in seen
        wait_for(sub, b"weights", lambda: learner.publish(TOPICS.policy, b"weights"))
        # The learner may not publish transitions.
        learner.publish(TOPICS.transitions("a0"), b"forged batch")
        learner.publish(TOPICS.policy, b"control-2")
        assert b"forged batch" not in wait_for(sub, b"control-2")


def test_acl_only_the_learner_answers_policy_latest(
    secure_router: str, opened: list[ZenohTransport]
) -> None:
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    evaluator = open_client(secure_router, "evaluator", PASSWORDS["evaluator"], opened)
    actor.declare_queryable(TOPICS.policy_latest, lambda _k: b"forged")
    learner.declare_queryable(TOPICS.policy_latest, lambda _k: b"real")
    deadline = time.monotonic() + WAIT_S
    replies: list[bytes] = []
    while b"real" not in replies and time.monotonic() < deadline:
        replies = evaluator.get(TOPICS.policy_latest, timeout_s=1.0)
    assert replies == [b"real"]


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make a test cert")
def test_tls_with_password(credentials: Path, tmp_path: Path, opened: list[ZenohTransport]) -> None:
    ca, key, cert = make_certificates(tmp_path)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = ZenohTransport.open("router", [endpoint], [], ROUTER_CONF, [
        f'transport/auth/usrpwd/dictionary_file:"{credentials}"',
        f'transport/link/tls/listen_certificate:"{cert}"',
        f'transport/link/tls/listen_private_key:"{key}"',
    ])  # fmt: skip
    opened.append(router)
    ca = f'transport/link/tls/root_ca_certificate:"{ca}"'
    actor = open_client(endpoint, "actor", PASSWORDS["actor"], opened, ca)
    received = threading.Event()
    with router.subscribe(TOPICS.all_transitions, lambda _k, _p: received.set()):
        deadline = time.monotonic() + WAIT_S
        while not received.is_set() and time.monotonic() < deadline:
            actor.publish(TOPICS.transitions("a0"), b"over tls")
            received.wait(0.05)
    assert received.is_set()
    with pytest.raises(TransportError, match="failed to open"):  # TLS, but a wrong password
        open_client(endpoint, "actor", "wrong", opened, ca, timeout_s=1.0)
    plain = endpoint.replace("tls/", "tcp/")
    with pytest.raises(TransportError, match="failed to open"):  # plain TCP to a TLS port
        open_client(plain, "actor", PASSWORDS["actor"], opened, timeout_s=1.0)
