"""Across machines, on one box: the learner and an actor in two network namespaces.

Two namespaces joined by a veth pair stand for two hosts (10.213.0.1/24 and
10.213.0.2/24, only inside the namespaces this test creates). The learner listens
on its namespace's address; the actor, in the other namespace, can reach it only
over the veth link. Skipped, with the reason, where namespaces cannot be made
(not root, no ``ip``, EPERM in a container). The namespaces are always deleted.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import Processes, read_json, wait_for

pytestmark = pytest.mark.netns

LEARNER_ADDR, ACTOR_ADDR = "10.213.0.1", "10.213.0.2"
BUDGET = 600


def ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["ip", *args], check=False, capture_output=True, text=True, timeout=10
    )


def must(*args: str) -> None:
    done = ip(*args)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


@pytest.fixture
def namespaces() -> Iterator[tuple[str, str]]:
    """(learner namespace, actor namespace), linked by veth; deleted afterwards."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to create network namespaces")
    if os.geteuid() != 0:
        pytest.skip("creating network namespaces needs root")
    tag = f"{os.getpid() % 100000}"
    ns_a, ns_b = f"scenaug-l{tag}", f"scenaug-a{tag}"
    veth_a, veth_b = f"sgl{tag}", f"sga{tag}"  # interface names: at most 15 characters
    made: list[str] = []
    try:
        for ns in (ns_a, ns_b):
            done = ip("netns", "add", ns)
            if done.returncode != 0:
                pytest.skip(f"cannot create a network namespace: {done.stderr.strip()}")
            made.append(ns)
        must("link", "add", veth_a, "type", "veth", "peer", "name", veth_b)
        for ns, dev, addr in ((ns_a, veth_a, LEARNER_ADDR), (ns_b, veth_b, ACTOR_ADDR)):
            must("link", "set", dev, "netns", ns)
            must("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            must("-n", ns, "link", "set", dev, "up")
            must("-n", ns, "link", "set", "lo", "up")
        yield ns_a, ns_b
    finally:
        for ns in made:
            ip(
                "netns", "del", ns
            )  # takes its end of the veth pair (and so both) with it
        ip("link", "del", veth_a)  # only there if moving it into a namespace failed


def free_port_in(ns: str, host: str) -> int:
    """A free port on ``host`` inside namespace ``ns`` (bind port 0 there)."""
    code = f"import socket; s = socket.socket(); s.bind(({host!r}, 0)); print(s.getsockname()[1])"
    out = subprocess.run(
        ["ip", "netns", "exec", ns, sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    return int(out.stdout.strip())


def test_actor_in_another_namespace_trains_with_the_learner(
    namespaces: tuple[str, str], tmp_path: Path
) -> None:
    ns_learner, ns_actor = namespaces
    port = free_port_in(ns_learner, LEARNER_ADDR)
    endpoint = f"tcp/{LEARNER_ADDR}:{port}"
    run_id = "netns"
    common = [
        "--seed", "3", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100",
        "--run-dir", str(tmp_path), "--run-id", run_id,
    ]  # fmt: skip
    run_root = tmp_path / run_id
    with Processes() as procs:
        learner = procs.start(
            "learner", ["learner", "--listen", endpoint, "--steps", str(BUDGET), *common], tmp_path,
            prefix=["ip", "netns", "exec", ns_learner],
        )  # fmt: skip
        actor = procs.start(
            "actor", ["actor", "--connect", endpoint, "--actor-id", "remote-0", *common], tmp_path,
            prefix=["ip", "netns", "exec", ns_actor],
        )  # fmt: skip
        wait_for(lambda: not learner.running(), 120, "the learner to spend its budget")
        assert learner.wait(5) == 0, learner.output()[-3000:]
        wait_for(lambda: not actor.running(), 15, "the actor to stop when told")
        summary = read_json(run_root / "learner_summary.json")
        sent = [read_json(p) for p in (run_root / "actors").glob("remote-0-*.json")]
    assert summary is not None and len(sent) == 1
    ident = f"remote-0:{sent[0]['incarnation']}"
    assert summary["learner/inserted"] >= BUDGET
    assert summary["learner/accepted_by_identity"] == {ident: sent[0]["sent"]}
    assert summary["learner/gaps"][ident] == 0
    assert summary["learner/updates"] > 0
    assert "actor remote-0 joined" in learner.output()
