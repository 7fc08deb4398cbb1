"""A zenoh client in its own process that a test drives line by line: a stand-in for
a user on another host (run it under ``ip netns exec``), holding whatever account
the test gives it.

    python tests/integration/zenoh_probe.py --connect tls/10.214.0.1:7447 --ca ca.crt \\
        --user viewer --password pw < commands > events

It opens one client session from ``deploy/launch/zenoh/secure-client.json5`` (the
shipped client config: TLS, user and password) and says ``{"ev": "opened"}``,
or ``{"ev": "refused", "error": ...}`` and exits 3 when the router refuses it.
Then it reads one JSON command per line on stdin, each with a ``ref`` that its
``{"ev": "done", "ref": ...}`` answer repeats::

    {"ref": 1, "op": "subscribe", "key": "scenaug/r/stats/**", "payloads": true}
    {"ref": 2, "op": "put", "key": "scenaug/r/policy", "payload": "<base64>"}
    {"ref": 3, "op": "get", "key": "scenaug/r/policy/latest", "timeout_s": 1.0}
    {"ref": 4, "op": "queryable", "key": "scenaug/r/policy/latest", "payload": "<base64>"}
    {"ref": 5, "op": "token", "key": "scenaug/r/alive/actor/a-0/t"}
    {"ref": 6, "op": "watch", "key": "scenaug/r/alive/*/*/*"}
    {"ref": 7, "op": "close", "handle": 4}

Samples of a subscription come as ``{"ev": "sample", "sub": <its ref>, "key", "digest",
"payload"}`` (``payload`` only if asked for), liveliness as ``{"ev": "alive", "sub",
"key", "join"}``. The transport is scenaug's own (:class:`ZenohTransport`), so this
process speaks exactly as the roles do. End of input closes the session.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import sys
import threading
from pathlib import Path
from typing import IO, Any

from scenaug.common.transport import Closeable, TransportError
from scenaug.common.transport.zenoh import ZenohTransport

CLIENT_CONF = Path(__file__).resolve().parents[2] / "deploy" / "launch" / "zenoh" / "secure-client.json5"
REFUSED = 3
_out = threading.Lock()
_events: list[IO[str]] = []


def own_stdout() -> None:
    """Keep fd 1 for the events alone: zenoh's own log lines go to stderr instead."""
    _events.append(os.fdopen(os.dup(1), "w"))
    os.dup2(2, 1)


def say(**event: Any) -> None:
    with _out:
        _events[0].write(json.dumps(event) + "\n")
        _events[0].flush()


def digest(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()[:16]


def overrides(args: argparse.Namespace) -> list[str]:
    """The shipped client config's TLS CA and account, as a deployment would set them."""
    out = [f'transport/link/tls/root_ca_certificate:"{args.ca}"'] if args.ca else ["transport/link/tls:{}"]
    if args.user is None:
        out.append("transport/auth/usrpwd:{}")  # no credentials at all
    else:
        out += [f'transport/auth/usrpwd/user:"{args.user}"', f'transport/auth/usrpwd/password:"{args.password}"']
    return out


class Driver:
    """Runs the commands against one session; handles are kept by their command's ref."""

    def __init__(self, transport: ZenohTransport) -> None:
        self.transport = transport
        self.handles: dict[int, Closeable] = {}

    def run(self, cmd: dict[str, Any]) -> dict[str, Any]:
        ref, op, key = int(cmd["ref"]), cmd["op"], cmd.get("key", "")
        t = self.transport
        if op == "subscribe":
            self.handles[ref] = t.subscribe(key, self._on_sample(ref, bool(cmd.get("payloads"))), capacity=4096)
        elif op == "put":
            t.publish(key, base64.b64decode(cmd["payload"]))
        elif op == "get":
            payload = base64.b64decode(cmd["payload"]) if cmd.get("payload") else None
            replies = t.get(key, timeout_s=float(cmd.get("timeout_s", 1.0)), payload=payload)
            return {"replies": [base64.b64encode(r).decode() for r in replies]}
        elif op == "queryable":
            reply = base64.b64decode(cmd["payload"])
            self.handles[ref] = t.declare_queryable(key, lambda _k: reply)
        elif op == "token":
            self.handles[ref] = t.liveliness_token(key)
        elif op == "watch":
            self.handles[ref] = t.watch_liveliness(key, self._on_alive(ref, True), self._on_alive(ref, False))
        elif op == "close":
            self.handles.pop(int(cmd["handle"])).close()
        else:
            raise ValueError(f"unknown op {op!r}")
        return {}

    @staticmethod
    def _on_sample(ref: int, payloads: bool) -> Any:
        def on_sample(key: str, payload: bytes) -> None:
            body = base64.b64encode(payload).decode() if payloads else None
            say(ev="sample", sub=ref, key=key, digest=digest(payload), payload=body)

        return on_sample

    @staticmethod
    def _on_alive(ref: int, join: bool) -> Any:
        return lambda key: say(ev="alive", sub=ref, key=key, join=join)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--ca", default=None, help="CA certificate (omit: no TLS settings at all)")
    parser.add_argument("--user", default=None, help="omit for a client without credentials")
    parser.add_argument("--password", default="")
    parser.add_argument("--open-timeout", type=float, default=5.0)
    args = parser.parse_args()
    own_stdout()
    try:
        transport = ZenohTransport.open(
            "client", [], [args.connect], str(CLIENT_CONF), overrides(args), connect_timeout_s=args.open_timeout
        )
    except TransportError as exc:
        say(ev="refused", error=str(exc))
        return REFUSED
    say(ev="opened")
    driver = Driver(transport)
    try:
        for line in sys.stdin:
            cmd = json.loads(line)
            say(ev="done", ref=cmd["ref"], **driver.run(cmd))
    finally:
        transport.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
