"""The secure configs: passwords, TLS and the access-control policies, on loopback.

Real zenoh sessions in this process: a router built from
``deploy/launch/zenoh/secure-router.json5`` and clients from ``secure-client.json5``,
with endpoints, the password file and certificate paths overridden per test.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from scenaug.common.errors import ConfigError
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import Stats
from scenaug.common.wire.topics import Topics
from scenaug.common.transport import Subscription, TransportError
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.deploy.launch.acl import access_control
from scenaug.deploy.cli import main

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "launch" / "zenoh"
ROUTER_CONF = str(DEPLOY / "secure-router.json5")
CLIENT_CONF = str(DEPLOY / "secure-client.json5")
WAIT_S = 10.0
PASSWORDS = {"learner": "pw-learner-1", "actor": "pw-actor-1", "evaluator": "pw-eval-1", "viewer": "pw-view-1"}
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


@pytest.mark.slow
def test_wrong_password_is_refused(secure_router: str, opened: list[ZenohTransport]) -> None:
    t0 = time.monotonic()
    with pytest.raises(TransportError, match="failed to open"):
        open_client(secure_router, "actor", "not-the-password", opened, timeout_s=1.0)
    assert time.monotonic() - t0 < WAIT_S
    with pytest.raises(TransportError, match="failed to open"):
        open_client(secure_router, "nobody", "x", opened, timeout_s=1.0)


def test_right_password_delivers(secure_router: str, opened: list[ZenohTransport]) -> None:
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    with learner.subscribe(TOPICS.everything) as sub:
        key = TOPICS.transitions("a0")
        wait_for(sub, b"batch", lambda: actor.publish(key, b"batch"))


def test_acl_only_the_learner_publishes_weights(secure_router: str, opened: list[ZenohTransport]) -> None:
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    watcher = open_client(secure_router, "learner", PASSWORDS["learner"], opened)  # receives transitions too
    with watcher.subscribe(TOPICS.everything, capacity=1024) as sub:
        # Declarations have propagated once an allowed put from the actor arrives.
        wait_for(sub, b"ready", lambda: actor.publish(TOPICS.stats("actor", "a0"), b"ready"))
        # Denied, then a positive control on an allowed key from the same session:
        # one subscriber, one source, so the control arriving means the denied put
        # would have arrived before it had the router forwarded it.
        actor.publish(TOPICS.policy, b"forged weights")
        actor.publish(TOPICS.stats("actor", "a0"), b"control")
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


def watch_joins(client: ZenohTransport, awaited: str) -> tuple[list[str], threading.Event]:
    """Every liveliness key that joins, as ``client`` sees them, and an event set once ``awaited`` has."""
    joined: list[str] = []
    seen = threading.Event()

    def on_join(key: str) -> None:
        joined.append(key)
        if key == awaited:
            seen.set()

    client.watch_liveliness(TOPICS.all_alive(), on_join, lambda _k: None)
    return joined, seen


def test_acl_each_role_reports_only_as_itself(secure_router: str, opened: list[ZenohTransport]) -> None:
    """The shared actor account may not publish the learner's stats nor hold the learner's
    presence token (an actor would take that token for a new learner session)."""
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    own_key = TOPICS.alive("actor", "a0", "t0")
    joined, own_token = watch_joins(learner, own_key)
    with learner.subscribe(TOPICS.all_stats, capacity=1024) as sub:
        wait_for(sub, b"ready", lambda: actor.publish(TOPICS.stats("actor", "a0"), b"ready"))
        actor.publish(TOPICS.stats("learner", "learner"), b"forged learner stats")
        actor.publish(TOPICS.stats("evaluator", "evaluator"), b"forged evaluator stats")
        actor.publish(TOPICS.stats("actor", "a0"), b"control")
        seen = wait_for(sub, b"control")
    assert b"forged learner stats" not in seen and b"forged evaluator stats" not in seen
    actor.liveliness_token(TOPICS.alive("learner", "learner", "forged"))
    actor.liveliness_token(own_key)  # declared after the forged one, on the same link
    assert own_token.wait(WAIT_S)
    assert TOPICS.alive("learner", "learner", "forged") not in joined


def settle(client: ZenohTransport, publisher: ZenohTransport) -> None:
    """Return once the router has handled every message ``client`` sent so far: a fresh
    subscription of its delivers (one link, handled in order)."""
    with client.subscribe(TOPICS.all_stats) as fresh:
        wait_for(fresh, b"mark", lambda: publisher.publish(TOPICS.stats("learner", "learner"), b"mark"))


def test_a_viewer_receives_the_stats_and_sends_nothing(secure_router: str, opened: list[ZenohTransport]) -> None:
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    viewer = open_client(secure_router, "viewer", PASSWORDS["viewer"], opened)
    watcher = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    mark = TOPICS.alive("learner", "learner", "mark")
    joined, marked = watch_joins(watcher, mark)
    denied = [viewer.subscribe(key) for key in (TOPICS.policy, TOPICS.control, TOPICS.everything)]
    with viewer.subscribe(TOPICS.all_stats) as view, watcher.subscribe(TOPICS.everything, capacity=1024) as watch:
        wait_for(view, b"stats", lambda: learner.publish(TOPICS.stats("learner", "learner"), b"stats"))
        learner.publish(TOPICS.policy, b"not for viewers")
        learner.publish(TOPICS.control, b"not for viewers")
        learner.publish(TOPICS.stats("learner", "learner"), b"after")
        assert set(wait_for(view, b"after")) <= {b"stats", b"after"}  # the puts before it came on the same links
        assert [sub.recv(timeout_s=0.0) for sub in denied[:2]] == [None, None]
        # `**` itself is denied; the session hands it what its stats subscription brings in.
        assert {item.key for item in iter(lambda: denied[2].recv(timeout_s=0.0), None)} <= {
            TOPICS.stats("learner", "learner")
        }
        assert b"not for viewers" in wait_for(watch, b"after")  # the learner's account receives them
        keys = [TOPICS.policy, TOPICS.control, TOPICS.eval, TOPICS.transitions("a0"), TOPICS.stats("learner", "learner")]
        for key in keys:
            viewer.publish(key, b"from the viewer")
        viewer.liveliness_token(TOPICS.alive("actor", "a0", "viewer"))
        viewer.declare_queryable(TOPICS.policy_latest, lambda _k: b"from the viewer")
        settle(viewer, learner)
        learner.publish(TOPICS.stats("learner", "learner"), b"last")
        assert b"from the viewer" not in wait_for(watch, b"last")
    learner.liveliness_token(mark)  # after the viewer's token was handled: it would have come first
    assert marked.wait(WAIT_S) and TOPICS.alive("actor", "a0", "viewer") not in joined
    learner.declare_queryable(TOPICS.policy_latest, lambda _k: b"weights")
    deadline = time.monotonic() + WAIT_S
    while watcher.get(TOPICS.policy_latest, timeout_s=0.5) != [b"weights"] and time.monotonic() < deadline:
        pass  # until the learner's queryable has propagated
    for _ in range(3):  # the viewer's own queryable answers nobody else
        assert watcher.get(TOPICS.policy_latest, timeout_s=0.5) == [b"weights"]
    fresh = open_client(secure_router, "viewer", PASSWORDS["viewer"], opened)
    assert fresh.get(TOPICS.policy_latest, timeout_s=0.5) == []  # and a viewer may not query


def test_acl_only_the_learner_serves_the_config_and_answers_joins(
    secure_router: str, opened: list[ZenohTransport]
) -> None:
    """An actor asks for the config and to join (a query with a payload) and gets the
    learner's answers; its own answers to either are denied at the router."""
    learner = open_client(secure_router, "learner", PASSWORDS["learner"], opened)
    actor = open_client(secure_router, "actor", PASSWORDS["actor"], opened)
    evaluator = open_client(secure_router, "evaluator", PASSWORDS["evaluator"], opened)
    actor.declare_queryable(TOPICS.config, lambda _k: b"forged config")
    actor.answer_requests(TOPICS.all_config_joins, lambda _k, _p: b"forged verdict")
    learner.declare_queryable(TOPICS.config, lambda _k: b"config")
    learner.answer_requests(TOPICS.all_config_joins, lambda _k, payload: b"verdict for " + payload)
    deadline = time.monotonic() + WAIT_S
    replies: list[bytes] = []
    while b"config" not in replies and time.monotonic() < deadline:
        replies = evaluator.get(TOPICS.config, timeout_s=1.0)
    assert replies == [b"config"]
    assert evaluator.get(TOPICS.config_join("evaluator", "evaluator"), payload=b"mine") == [b"verdict for mine"]


@pytest.mark.slow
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


def viewer_snippet(replacements: dict[str, str]) -> str:
    """deploy/README.md's viewer snippet, as written there, with this test's addresses and paths."""
    section = (DEPLOY.parents[1] / "README.md").read_text().split("### A read-only view", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "no python block under 'A read-only view'"
    code = match.group(1)
    for old, new in replacements.items():
        assert code.count(old) == 1, f"the snippet no longer has {old!r}"
        code = code.replace(old, new)
    return code


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI to make a test cert")
def test_the_readme_viewer_snippet_reads_the_stats(credentials: Path, tmp_path: Path, opened: list[ZenohTransport]) -> None:
    ca, key, cert = make_certificates(tmp_path)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = ZenohTransport.open("router", [endpoint], [], ROUTER_CONF, [
        f'transport/auth/usrpwd/dictionary_file:"{credentials}"',
        f'transport/link/tls/listen_certificate:"{cert}"',
        f'transport/link/tls/listen_private_key:"{key}"',
    ])  # fmt: skip
    opened.append(router)
    code = viewer_snippet({"certs/ca.crt": str(ca), "tls/192.168.1.10:7447": endpoint, '"exp1"': '"sec"'})
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=DEPLOY.parents[2], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "SCENAUG_VIEWER_PASSWORD": PASSWORDS["viewer"]})  # fmt: skip
    stats = Codec().encode(Stats(role="learner", sender_id="learner", metrics={"learner/updates": 3, "learner/inserted": 96}))
    deadline = time.monotonic() + 60
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            router.publish(TOPICS.stats("learner", "learner"), stats)  # the learner's stats, once a second in a run
            try:
                proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                pass
    finally:
        if proc.poll() is None:
            proc.kill()
    out, err = proc.communicate(timeout=10)
    assert (proc.returncode, out) == (0, "updates 3, transitions 96\n"), err[-2000:]


# ---- per-actor accounts (`scenaug secure-router`) ------------------------------------------
# Issue 8 item 4: with the shared ``actor`` account any client could publish on
# ``transitions/a0`` and read every actor's incarnation.

T = Topics("acl")


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[dict[str, ZenohTransport]]:
    """A router from ``scenaug secure-router`` and clients for learner, a0 and a1."""
    conf, creds = tmp_path / "router.json5", tmp_path / "credentials.txt"
    assert main(["secure-router", "--actors", "a0,a1", "--out", str(conf), "--credentials", str(creds)]) == 0
    assert stat.S_IMODE(creds.stat().st_mode) == 0o600
    passwords = dict(line.split(":", 1) for line in creds.read_text().splitlines())
    assert set(passwords) == {"learner", "evaluator", "a0", "a1", "viewer"}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sessions = {"router": ZenohTransport.open("router", [endpoint], [], str(conf), [NO_TLS])}
    try:
        for user in ("learner", "a0", "a1"):
            sessions[user] = ZenohTransport.open("client", [], [endpoint], None, [
                f'transport/auth/usrpwd/user:"{user}"', f'transport/auth/usrpwd/password:"{passwords[user]}"',
            ], connect_timeout_s=3.0)  # fmt: skip
        yield sessions
    finally:
        for session in reversed(sessions.values()):
            session.close()


def test_an_actor_cannot_publish_as_another(fleet: dict[str, ZenohTransport]) -> None:
    with fleet["learner"].subscribe(T.all_transitions, capacity=1024) as sub:
        wait_for(sub, b"a0 batch", lambda: fleet["a0"].publish(T.transitions("a0"), b"a0 batch"))
        fleet["a1"].publish(T.transitions("a0"), b"forged by a1")  # denied at the router
        seen = wait_for(sub, b"a1 batch", lambda: fleet["a1"].publish(T.transitions("a1"), b"a1 batch"))
        assert b"forged by a1" not in seen


def test_only_the_learner_receives_transitions(fleet: dict[str, ZenohTransport]) -> None:
    with fleet["a1"].subscribe(T.everything, capacity=1024) as spy, fleet["learner"].subscribe(T.everything) as sub:
        wait_for(sub, b"secret", lambda: fleet["a0"].publish(T.transitions("a0"), b"secret"))
        seen = wait_for(spy, b"stats", lambda: fleet["a0"].publish(T.stats("actor", "a0"), b"stats"))
        fleet["a0"].publish(T.transitions("a0"), b"secret 2")  # a1's subscription has surely propagated
        fleet["a0"].publish(T.stats("actor", "a0"), b"after")
        seen += wait_for(spy, b"after")
        assert b"secret" not in seen and b"secret 2" not in seen


def test_an_actor_holds_only_its_own_presence(fleet: dict[str, ZenohTransport]) -> None:
    seen: list[str] = []
    fleet["learner"].watch_liveliness(T.all_alive("actor"), seen.append, lambda _k: None)
    fleet["a1"].liveliness_token(T.alive("actor", "a0", "forged"))
    fleet["a1"].liveliness_token(T.alive("actor", "a1", "t1"))
    deadline = time.monotonic() + 10
    while T.alive("actor", "a1", "t1") not in seen and time.monotonic() < deadline:
        time.sleep(0.05)
    assert T.alive("actor", "a1", "t1") in seen
    assert T.alive("actor", "a0", "forged") not in seen


def test_per_actor_accounts_join_through_the_learner_only(fleet: dict[str, ZenohTransport]) -> None:
    fleet["a1"].answer_requests(T.all_config_joins, lambda _k, _p: b"forged verdict")
    fleet["learner"].declare_queryable(T.config, lambda _k: b"config")
    fleet["learner"].answer_requests(T.all_config_joins, lambda key, payload: key.encode() + b" " + payload)
    deadline = time.monotonic() + WAIT_S
    replies: list[bytes] = []
    while not replies and time.monotonic() < deadline:
        replies = fleet["a0"].get(T.config, timeout_s=1.0)
    assert replies == [b"config"]
    assert fleet["a0"].get(T.config_join("actor", "a0"), payload=b"{}") == [T.config_join("actor", "a0").encode() + b" {}"]


def test_bad_actor_ids_are_refused() -> None:
    with pytest.raises(ConfigError, match="actor id 'a/b'"):
        access_control(["a/b"])
    with pytest.raises(ConfigError, match="learner's account"):
        access_control(["learner"])
    acl = access_control(["x"])
    actor_rule = next(r for r in acl["rules"] if r["id"] == "actor-x-publish")
    assert actor_rule["key_exprs"][0] == "scenaug/*/transitions/x"
    with pytest.raises(ConfigError, match="viewer 'x': that name is an actor's account"):
        access_control(["x"], ["x"])
    with pytest.raises(ConfigError, match="viewer 'evaluator': that name is the evaluator's account"):
        access_control(["x"], ["evaluator"])
    assert "viewers" not in {s["id"] for s in access_control(["x"], [])["subjects"]}


# ---- a refused client says so (issue 23) ------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("login", ["wrong-password", "no-user"])
def test_a_refused_actor_says_authentication_refused_in_one_line(secure_router: str, tmp_path: Path, login: str) -> None:
    """Before: zenoh's colored `Received a close message ... in response to an OpenSyn` on every
    retry, between `waiting for the learner` lines, forever: it looked like a learner that is down."""
    creds = [f"--zenoh-config={CLIENT_CONF}", f"--zenoh={NO_TLS}"]
    if login == "wrong-password":
        creds += ['--zenoh=transport/auth/usrpwd/user:"actor"', '--zenoh=transport/auth/usrpwd/password:"not-it"']
    else:
        creds += ["--zenoh=transport/auth/usrpwd:{}"]
    argv = [sys.executable, "-m", "scenaug.deploy.cli", "actor", "--connect", secure_router, "--run-id", "sec",
            "--actor-id", "b-0", *creds]  # fmt: skip
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, (done.stdout[-2000:], done.stderr[-2000:])
    errors = [ln for ln in done.stderr.splitlines() if "error" in ln.lower()]
    who = "user 'actor'" if login == "wrong-password" else "this client gives no user and password"
    assert errors == [
        f"scenaug actor: error: authentication refused by the router at {secure_router} ({who}; the learner may be up): "
        'check transport/auth/usrpwd/user and password (--zenoh, --zenoh-config; deploy/README.md, "Passwords")'
    ], done.stderr[-2000:]
    assert "in response to an" not in done.stdout + done.stderr and "\x1b[" not in done.stdout + done.stderr
    assert not (tmp_path / "runs" / "sec").exists()  # the refused start left nothing behind
