"""Two hosts on one box: network namespaces joined by a veth pair (root only).

    with linked_namespaces("sgsec", "10.214.0.1", "10.214.0.2") as link:
        endpoint = f"tls/10.214.0.1:{free_port_in(link.server_ns, '10.214.0.1')}"
        subprocess.Popen([*in_ns(link.server_ns), sys.executable, ...])

The same recipe, skip reasons included, as ``test_netns.py``: skipped where
namespaces cannot be made (no ``ip``, not root, EPERM in a container); the
namespaces, and with them both ends of the veth pair, are always deleted.
Nothing is added to the box's own namespace.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest


def ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], check=False, capture_output=True, text=True, timeout=10)


def must(*args: str) -> None:
    done = ip(*args)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


@dataclass(frozen=True)
class NamespaceLink:
    server_ns: str
    """The host that listens (the learner's)."""
    client_ns: str
    """The other host (actors, other users)."""


def in_ns(ns: str) -> list[str]:
    """The command prefix that runs a program inside namespace ``ns``."""
    return ["ip", "netns", "exec", ns]


@contextmanager
def linked_namespaces(name: str, server_addr: str, client_addr: str) -> Iterator[NamespaceLink]:
    """Namespaces ``<name>-s<pid>`` and ``<name>-c<pid>`` with the given /24 addresses."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to create network namespaces")
    if os.geteuid() != 0:
        pytest.skip("creating network namespaces needs root")
    tag = f"{os.getpid() % 100000}"
    ns_s, ns_c = f"{name}-s{tag}", f"{name}-c{tag}"
    veth_s, veth_c = f"{name[:4]}s{tag}", f"{name[:4]}c{tag}"  # interface names: at most 15 characters
    made: list[str] = []
    try:
        for ns in (ns_s, ns_c):
            done = ip("netns", "add", ns)
            if done.returncode != 0:
                pytest.skip(f"cannot create a network namespace: {done.stderr.strip()}")
            made.append(ns)
        must("link", "add", veth_s, "type", "veth", "peer", "name", veth_c)
        for ns, dev, addr in ((ns_s, veth_s, server_addr), (ns_c, veth_c, client_addr)):
            must("link", "set", dev, "netns", ns)
            must("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            must("-n", ns, "link", "set", dev, "up")
            must("-n", ns, "link", "set", "lo", "up")
        yield NamespaceLink(ns_s, ns_c)
    finally:
        for ns in made:
            ip("netns", "del", ns)  # takes its end of the veth pair (and so both) with it
        ip("link", "del", veth_s)  # only there if moving it into a namespace failed


def free_port_in(ns: str, host: str) -> int:
    """A free port on ``host`` inside namespace ``ns`` (bind port 0 there)."""
    code = f"import socket; s = socket.socket(); s.bind(({host!r}, 0)); print(s.getsockname()[1])"
    out = subprocess.run([*in_ns(ns), sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=True)
    return int(out.stdout.strip())
