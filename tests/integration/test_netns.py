"""Across machines, on one box: the learner and an actor in two network namespaces.

Two namespaces joined by a veth pair stand for two hosts (10.213.0.1/24 and
10.213.0.2/24, only inside the namespaces this test creates). The learner listens
on its namespace's address; the actor, in the other namespace, can reach it only
over the veth link. Skipped, with the reason, where namespaces cannot be made
(not root, no ``ip``, EPERM in a container). The namespaces are always deleted.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from .conftest import Proc, Processes, read_json, wait_for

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


@dataclass(frozen=True)
class Link:
    learner_ns: str
    actor_ns: str
    learner_dev: str
    """The learner's end of the veth pair (set it down to cut the link)."""


@pytest.fixture
def namespaces() -> Iterator[Link]:
    """The learner's and the actor's namespaces, linked by veth; deleted afterwards."""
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
        yield Link(ns_a, ns_b, veth_a)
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


def start_pair(
    procs: Processes, link: Link, tmp_path: Path, budget: int, common: list[str]
) -> tuple[Proc, Proc]:
    """The learner in its namespace and actor ``remote-0`` in the other, over the veth link."""
    endpoint = f"tcp/{LEARNER_ADDR}:{free_port_in(link.learner_ns, LEARNER_ADDR)}"
    learner = procs.start(
        "learner", ["learner", "--listen", endpoint, "--steps", str(budget), *common], tmp_path,
        prefix=["ip", "netns", "exec", link.learner_ns],
    )  # fmt: skip
    actor = procs.start(
        "actor", ["actor", "--connect", endpoint, "--actor-id", "remote-0", *common], tmp_path,
        prefix=["ip", "netns", "exec", link.actor_ns],
    )  # fmt: skip
    return learner, actor


def finish_pair(learner: Proc, actor: Proc, run_root: Path) -> tuple[dict[str, Any], dict[str, Any], str]:
    """After the learner spent its budget: exit codes, then (learner summary, the actor's
    summary, its identity as the summary names it)."""
    assert learner.wait(5) == 0, learner.output()[-3000:]
    wait_for(lambda: not actor.running(), 15, "the actor to stop when told")
    summary = read_json(run_root / "learner_summary.json")
    sent = [read_json(p) for p in (run_root / "actors").glob("remote-0-*.json")]
    assert summary is not None and len(sent) == 1
    return summary, sent[0], f"remote-0:{sent[0]['incarnation']}"


def test_actor_in_another_namespace_trains_with_the_learner(namespaces: Link, tmp_path: Path) -> None:
    run_id = "netns"
    common = [
        "--seed", "3", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100",
        "--run-dir", str(tmp_path), "--run-id", run_id,
    ]  # fmt: skip
    run_root = tmp_path / run_id
    with Processes() as procs:
        learner, actor = start_pair(procs, namespaces, tmp_path, BUDGET, common)
        wait_for(lambda: not learner.running(), 120, "the learner to spend its budget")
        summary, sent, ident = finish_pair(learner, actor, run_root)
    assert summary["learner/inserted"] >= BUDGET
    assert summary["learner/accepted_by_identity"] == {ident: sent["sent"]}
    assert summary["learner/gaps"][ident] == 0
    assert summary["learner/updates"] > 0
    assert "actor remote-0 joined" in learner.output()


OUTAGE_S = 10.0
OUTAGE_BUDGET = 4000
STREAMING = ["--set", "limiter.target_ratio=0.1", "--set", "limiter.credit_batch=512"]
"""Credit in chunks of 512 and one update per 10 transitions (the insert cap out of reach):
the actor always holds hundreds of transitions of credit, so at the cut it goes on
publishing them into the dead link."""


def silences(log: str, actor_id: str) -> list[float]:
    """The learner's "actor <id> silent for N s, back" lines (learner/fleet/silence.py), in seconds."""
    return [float(s) for s in re.findall(rf"actor {re.escape(actor_id)} silent for ([0-9.]+) s, back", log)]


@pytest.mark.slow  # about 45 s: the fleet's start, the 10 s outage and the rest of the budget
def test_a_10s_link_outage_loses_nothing_and_the_learner_logs_the_gap(namespaces: Link, tmp_path: Path) -> None:
    """Issue 12: the veth link goes down for 10 s (and until both sides have seen the other
    leave) while the actor streams. What it sent into the dead link is lost with the zenoh
    session; when the learner comes back the actor rewinds to what was acknowledged and sends
    the rest again (actors/unacked.py), so every transition is stored once: sent = accepted,
    no gap, none twice. (Issue 8 item 1, the outage that wedged the credit for good, is
    covered on the way: the budget is spent.)"""
    common = [
        "--seed", "5", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100", *STREAMING,
        "--run-dir", str(tmp_path), "--run-id", "outage",
    ]  # fmt: skip
    run_root = tmp_path / "outage"
    with Processes() as procs:
        learner, actor = start_pair(procs, namespaces, tmp_path, OUTAGE_BUDGET, common)
        wait_for(lambda: "training starts" in learner.output(), 120, "training over the link")
        must("-n", namespaces.learner_ns, "link", "set", namespaces.learner_dev, "down")
        t_down = time.monotonic()
        try:
            wait_for(lambda: "learner gone" in actor.output(), 60, "the actor to see the learner gone")
            wait_for(lambda: "actor remote-0 gone" in learner.output(), 60, "the learner to see the actor gone")
            time.sleep(max(0.0, OUTAGE_S - (time.monotonic() - t_down)))  # the outage's length, not a wait
        finally:
            must("-n", namespaces.learner_ns, "link", "set", namespaces.learner_dev, "up")
        outage_s = time.monotonic() - t_down
        assert learner.running(), learner.output()[-3000:]
        wait_for(lambda: not learner.running(), 90, "the learner to spend its budget after the outage")
        summary, sent, ident = finish_pair(learner, actor, run_root)
    assert summary["learner/inserted"] >= OUTAGE_BUDGET
    assert summary["learner/accepted_by_identity"] == {ident: sent["sent"]}
    assert summary["learner/gaps"][ident] == 0
    assert sent["resent"] > 0  # it rewound to the acknowledged position when the learner came back
    assert summary["learner/duplicate_rows"] <= sent["resent"]  # what it had already: only resent rows
    gaps = silences(learner.output(), "remote-0")
    assert len(gaps) == 1 and outage_s <= gaps[0] <= outage_s + 30, (gaps, outage_s)
    assert learner.output().count("actor remote-0 joined") >= 2  # it came back, same incarnation
