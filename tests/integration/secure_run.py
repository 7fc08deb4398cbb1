"""A learner behind TLS, passwords and the ACL on one host; every other account on another.

Used by ``test_security_netns.py``. The learner runs ``scenaug learner`` in the
server namespace with a router config from ``deploy/`` (the shipped
``secure-router.json5`` or one written by ``scenaug secure-router``); each other
account is a :class:`~probes.Probe` process, or the real ``scenaug actor``, in
the client namespace, reaching the learner only over the veth link::

    run = start_runs(link, tmp, ("generated",), procs)["generated"]  # certificates, passwords, config, learner
    actor = run.probe("actor")                       # a probe process holding the actor's account
    actor.put(run.topics.policy, forged_weights(...))
    run.settle(actor, "actor")                       # the router has handled all the probe sent so far
    run.learner_stats()["learner/inserted"]          # the learner's newest stats, as the viewer feed saw them

Forged payloads are built here with the wire codec, so that each is one a
receiver would take, were it delivered: what stops it is the ACL alone.
"""

from __future__ import annotations

import itertools
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import load_config
from scenaug.common.runs import Identity, config_fingerprint, new_incarnation
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import ConfigJoin, JoinVerdict, PolicyWeights, RunConfig, Stats, TransitionBatch
from scenaug.common.wire.topics import Topics

from .conftest import CLI, Proc, Processes
from .netns import NamespaceLink, free_port_in, in_ns
from .probes import Probe

Router = Literal["generated", "shipped"]
DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "launch" / "zenoh"
SERVER_ADDR, CLIENT_ADDR = "10.214.0.1", "10.214.0.2"
RUN_ID = "secure"
ACTOR_ID = "a-0"
FORGED_VERSION = 4242
SETTINGS = ["--seed", "7", "--set", "replay.min_size=100000"]
"""A learner that never trains: its weights stay the v0 it publishes at start."""
LEARNER_ONLY = ["--steps", "10000000"]
CODEC = Codec()


def make_certificates(directory: Path, address: str) -> tuple[Path, Path, Path]:
    """A throwaway CA and a router certificate for ``address`` (deploy/README.md's recipe)."""
    ca_key, ca, key, csr, cert = (directory / n for n in ("ca.key", "ca.crt", "router.key", "router.csr", "router.crt"))
    ext = directory / "router.ext"
    ext.write_text(f"subjectAltName=IP:{address}\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n")  # fmt: skip
    commands = [
        ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-keyout", ca_key, "-out", ca,
         "-subj", "/CN=scenaug test CA"],
        ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", "/CN=learner"],
        ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-days", "1", "-out", cert,
         "-extfile", ext],
    ]  # fmt: skip
    for args in commands:
        subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, timeout=60)
    return ca, key, cert


class Accounts(NamedTuple):
    users: dict[str, str]
    """The user each role logs in as (``actor`` -> ``a-0`` with per-actor accounts)."""
    passwords: dict[str, str]
    """By user, as the router's password file has them."""


def router_setup(router: Router, tmp: Path, endpoint: str, tls: TLS) -> tuple[list[str], Accounts]:
    """The learner's zenoh flags for one router config from ``deploy/``, and its accounts."""
    creds = tmp / "credentials.txt"
    if router == "generated":  # as deploy/README.md recommends: `scenaug secure-router`
        conf = tmp / "router.json5"
        subprocess.run([*CLI, "secure-router", "--actors", ACTOR_ID, "--out", conf, "--credentials", creds,
                        "--certificate", tls.cert, "--key", tls.key, "--listen", endpoint],
                       check=True, capture_output=True, timeout=60)  # fmt: skip
        flags = ["--zenoh-config", str(conf)]
        actor_user = ACTOR_ID
    else:  # the shipped file, with this test's paths for what deploy/README.md says to provide
        creds.write_text("".join(f"{u}:{u}-pw-{i}\n" for i, u in enumerate(["learner", "actor", "evaluator", "viewer"])))
        flags = ["--zenoh-config", str(DEPLOY / "secure-router.json5"),
                 "--zenoh", f'transport/auth/usrpwd/dictionary_file:"{creds}"',
                 "--zenoh", f'transport/link/tls/listen_certificate:"{tls.cert}"',
                 "--zenoh", f'transport/link/tls/listen_private_key:"{tls.key}"']  # fmt: skip
        actor_user = "actor"
    passwords = dict(line.split(":", 1) for line in creds.read_text().splitlines())
    users = {"learner": "learner", "actor": actor_user, "evaluator": "evaluator", "viewer": "viewer"}
    return flags, Accounts(users, passwords)


@dataclass
class SecureRun:
    link: NamespaceLink
    tmp: Path
    endpoint: str
    ca: Path
    accounts: Accounts
    procs: Processes
    running: list[Proc] = field(default_factory=list)
    """Processes that must not exit while a test waits: the learner, and the actor while it runs."""
    feed: Probe | None = None
    feed_sub: int = 0
    probes: list[Probe] = field(default_factory=list)
    started: Iterator[int] = field(default_factory=itertools.count)
    """Numbers the probes' log files."""
    topics: Topics = field(default_factory=lambda: Topics(RUN_ID))

    @classmethod
    def launch(cls, link: NamespaceLink, tmp: Path, router: Router, procs: Processes, tls: TLS, port: int) -> SecureRun:
        """Start the learner and the viewer feed; :meth:`ready` waits for them."""
        tmp.mkdir(parents=True, exist_ok=True)
        endpoint = f"tls/{SERVER_ADDR}:{port}"
        flags, accounts = router_setup(router, tmp, endpoint, tls)
        run = cls(link, tmp, endpoint, tls.ca, accounts, procs)
        learner = procs.start("learner", ["learner", "--listen", endpoint, *flags, *LEARNER_ONLY, *run.run_args()], tmp,
                              prefix=in_ns(link.server_ns))  # fmt: skip
        run.running.append(learner)
        run.feed = run.probe("viewer", open_timeout_s=60.0)  # it waits for the learner to listen
        run.probes.remove(run.feed)
        return run

    def ready(self) -> SecureRun:
        assert self.feed is not None
        self.feed_sub = self.feed.subscribe(self.topics.all_stats, payloads=True)
        self.wait(lambda: self.learner_stats(), 60, "the learner's first stats")
        return self

    def run_args(self) -> list[str]:
        return ["--run-dir", str(self.tmp), "--run-id", RUN_ID, *SETTINGS]

    def user(self, role: str) -> str:
        return self.accounts.users[role]

    def password(self, role: str) -> str:
        return self.accounts.passwords[self.user(role)]

    @property
    def learner(self) -> Proc:
        return self.running[0]

    def probe(self, role: str | None, password: str | None = None, *, ca: bool = True,
              endpoint: str | None = None, open_timeout_s: float = 5.0) -> Probe:  # fmt: skip
        """A probe on the client host: ``role``'s account (``password`` to give a wrong one),
        None for no credentials at all."""
        user = None if role is None else self.accounts.users.get(role, role)  # else a user the router lacks
        pw = password if password is not None or user is None else self.accounts.passwords.get(user, "")
        name = f"probe-{next(self.started)}-{role or 'anonymous'}"
        probe = Probe.start(endpoint or self.endpoint, self.ca if ca else None, user, pw or "",
                            self.tmp / f"{name}.log", in_ns(self.link.client_ns), open_timeout_s)  # fmt: skip
        self.probes.append(probe)
        return probe

    def start_actor(self) -> Proc:
        """The real ``scenaug actor`` on the client host, with the shipped client config and the actor's account."""
        zenoh = [f'transport/link/tls/root_ca_certificate:"{self.ca}"',
                 f'transport/auth/usrpwd/user:"{self.user("actor")}"',
                 f'transport/auth/usrpwd/password:"{self.password("actor")}"']  # fmt: skip
        argv = ["actor", "--connect", self.endpoint, "--actor-id", ACTOR_ID,
                "--zenoh-config", str(DEPLOY / "secure-client.json5"), *sum((["--zenoh", z] for z in zenoh), []),
                *self.run_args()]  # fmt: skip
        actor = self.procs.start("actor", argv, self.tmp, prefix=in_ns(self.link.client_ns))
        self.running.append(actor)
        return actor

    def stop(self, proc: Proc) -> None:
        self.running.remove(proc)
        proc.kill()

    # ---- what the viewer feed saw ------------------------------------
    def stats_of(self, role: str, sender: str, after: float = 0.0) -> list[dict[str, Any]]:
        """Every stats message of ``role/sender`` the feed read after ``after`` (monotonic), oldest first."""
        assert self.feed is not None
        key = self.topics.stats(role, sender)
        return [CODEC.decode(s.payload, Stats).metrics | {"at": s.at}
                for s in self.feed.samples(self.feed_sub, after) if s.key == key and s.payload is not None]  # fmt: skip

    def learner_stats(self, after: float = 0.0) -> dict[str, Any]:
        """The learner's newest stats ({} before the first); forged ones (no counters) are skipped."""
        found = [s for s in self.stats_of("learner", "learner", after) if "learner/inserted" in s]
        return found[-1] if found else {}

    def wait(self, predicate: Callable[[], Any], timeout_s: float = 20.0, what: str = "condition") -> Any:
        """Poll ``predicate`` against a deadline; a learner (or running actor) that exits fails at once."""
        assert self.feed is not None

        def check() -> Any:
            for proc in self.running:
                if not proc.running():
                    raise AssertionError(f"the {proc.name} exited:\n{proc.output()[-3000:]}")
            return predicate()

        return self.feed.wait(check, timeout_s, what)

    def settle(self, probe: Probe, role: str) -> float:
        """Wait until the router has handled everything ``probe`` sent so far; return when.

        A fresh subscription's first sample means the router has processed its
        declaration, and so (one link, handled in order) every message the probe
        sent before it: a forwarded one is already queued to its receivers. The
        learner's Control comes every 50 ms; a viewer may only have the stats (1 s)."""
        sub = probe.subscribe(self.topics.all_stats if role == "viewer" else self.topics.control)
        probe.wait(lambda: probe.samples(sub), 20, "a first stats sample on a fresh subscription")
        probe.close_handle(sub)
        return time.monotonic()

    def close_probes(self) -> None:
        """End every probe but the feed (each test's own), all at once."""
        probes, self.probes = self.probes, []
        for probe in probes:
            probe.end_input()
        for probe in probes:
            probe.close()

    def close(self) -> None:
        self.close_probes()
        if self.feed is not None:
            self.feed.close()


class TLS(NamedTuple):
    ca: Path
    key: Path
    cert: Path


def start_runs(link: NamespaceLink, tmp: Path, routers: tuple[Router, ...], procs: Processes) -> dict[Router, SecureRun]:
    """One learner per router config, on one certificate, started together (their
    start-up overlaps); returned once each has published its first stats."""
    tls = TLS(*make_certificates(tmp, SERVER_ADDR))
    ports: set[int] = set()
    while len(ports) < len(routers):
        ports.add(free_port_in(link.server_ns, SERVER_ADDR))
    runs: list[SecureRun] = []
    try:
        for router, port in zip(routers, sorted(ports)):
            runs.append(SecureRun.launch(link, tmp / router, router, procs, tls, port))
        return {router: run.ready() for router, run in zip(routers, runs)}
    except BaseException:  # the caller gets nothing to close: end the probes here (procs ends the learners)
        for run in runs:
            run.close()
        raise


# ---- forgeries: payloads each receiver would take ----------------------------------
def forged_weights(real: bytes, version: int = FORGED_VERSION) -> bytes:
    """The learner's weights message with every parameter changed, a higher version and
    another session: a new session always wins in an actor's :class:`WeightClient`. The
    ``obs_scale`` buffer is kept: an actor refuses weights built for other observation limits."""
    msg = CODEC.decode(real, PolicyWeights)
    tensors = {name: t if name == "obs_scale" else np.full_like(t, 0.25) for name, t in msg.tensors.items()}
    return CODEC.encode(PolicyWeights(
        version=version, learner_generation=msg.learner_generation, learner_session="forged",
        learner_updates=msg.learner_updates + 1, env_steps=msg.env_steps, tensors=tensors,
    ))  # fmt: skip


def forged_batch(ident: Identity, first_seq: int, n: int, key: bytes | None = None) -> bytes:
    """A valid batch of actor ``a-0``'s transitions ``first_seq`` .. ``first_seq + n - 1``
    under incarnation ``ident``, on this run's config, signed with ``key`` (the one its
    admission gave, see :func:`admit`): one the learner takes from its key."""
    cfg = load_config("sac_saug")  # the learner's preset; its --set touches no fingerprinted section
    dim = ObsLayout.from_env(cfg.env).dim
    obs = np.random.default_rng(first_seq).uniform(0.0, 0.5, (n, dim))
    batch = TransitionBatch.build(
        actor_id=ident.actor_id, incarnation=ident.incarnation, batch_seq=first_seq, first_seq=first_seq,
        config_fingerprint=config_fingerprint(cfg), episode_id=np.zeros(n), step=np.arange(n),
        rho=np.ones(n), policy_version=np.full(n, -1), observation=obs, action=np.zeros((n, 2)),
        reward=np.zeros(n), next_observation=obs, terminal=np.zeros(n, bool), truncated=np.zeros(n, bool),
        controller=np.ones(n),
    )  # fmt: skip
    return CODEC.encode(batch if key is None else batch.signed(key))


def admit(probe: Probe, topics: Topics, ident: Identity) -> bytes:
    """Admit ``ident`` as an actor does, from ``probe``'s account: hold its token, fetch the
    served config, join with it and the incarnation's tag; the batch key of the acceptance."""
    probe.token(topics.alive("actor", ident.actor_id, ident.public.tag))
    served = CODEC.decode(probe.get(topics.config, timeout_s=5.0)[0], RunConfig)
    request = CODEC.encode(ConfigJoin(source="", values=served.values, tag=ident.public.tag))
    deadline = time.monotonic() + 30.0  # past the zenoh lease: an a-0 killed by an earlier test may linger
    while True:  # the token may reach the learner after the first ask, an old a-0 may be alive: it says retry
        verdict = CODEC.decode(probe.get(topics.config_join("actor", ident.actor_id), 5.0, request)[0], JoinVerdict)
        if verdict.accepted or not verdict.retry or time.monotonic() > deadline:
            break
        time.sleep(0.2)  # the poll interval of a wait on the learner's view of the token
    assert verdict.accepted, verdict
    return bytes.fromhex(verdict.batch_key)


def fresh_identity() -> Identity:
    return Identity(ACTOR_ID, new_incarnation())


def forged_stats(role: str, sender: str, mark: int) -> bytes:
    return CODEC.encode(Stats(role=role, sender_id=sender, metrics={"probe/mark": mark}))
