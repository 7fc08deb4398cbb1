"""The test's side of :mod:`zenoh_probe`: start a probe process, send it commands, wait on its events.

    with Probe.start(endpoint, ca, "viewer", password, prefix=["ip", "netns", "exec", ns]) as view:
        stats = view.subscribe(topics.all_stats, payloads=True)
        view.wait(lambda: view.samples(stats), 10, "a stats sample")
        view.put(topics.policy, b"forged")          # returns once the probe has sent it

A reader thread collects every event line; each wait polls the collected events
against a deadline (no sleeps), and a probe that died says so with its stderr.
"""

from __future__ import annotations

import base64
import itertools
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Self, TypeVar

T = TypeVar("T")
PROBE = Path(__file__).resolve().with_name("zenoh_probe.py")
WAIT_S = 15.0


@dataclass(frozen=True)
class Sample:
    key: str
    digest: str
    payload: bytes | None
    at: float
    """time.monotonic() when the test process read it."""


class Probe:
    """One probe process: an account on another host, driven by the test."""

    def __init__(self, argv: list[str], log_path: Path, open_timeout_s: float) -> None:
        self._err = open(log_path, "wb")  # noqa: SIM115 - closed in close()
        self.popen = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._err, start_new_session=True
        )
        self.log_path = log_path
        self.open_timeout_s = open_timeout_s
        self.events: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._refs = itertools.count(1)
        assert self.popen.stdout is not None
        threading.Thread(target=self._read, args=(self.popen.stdout,), daemon=True).start()

    @classmethod
    def start(
        cls, endpoint: str, ca: Path | None, user: str | None, password: str, log_path: Path,
        prefix: list[str] | None = None, open_timeout_s: float = 5.0,
    ) -> Probe:
        argv = [*(prefix or []), sys.executable, str(PROBE), "--connect", endpoint,
                "--open-timeout", str(open_timeout_s)]  # fmt: skip
        if ca is not None:
            argv += ["--ca", str(ca)]
        if user is not None:
            argv += [f"--user={user}", f"--password={password}"]  # a generated password may start with "-"
        return cls(argv, log_path, open_timeout_s)

    def _read(self, stream: IO[bytes]) -> None:
        for line in stream:
            event = json.loads(line)
            event["at"] = time.monotonic()
            with self._lock:
                self.events.append(event)

    def _find(self, pred: Callable[[dict[str, Any]], bool]) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.events if pred(e)]

    def wait(self, predicate: Callable[[], T], timeout_s: float = WAIT_S, what: str = "condition") -> T:
        """Poll ``predicate`` until truthy; AssertionError (with the probe's stderr) at the deadline."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() >= deadline or (self.popen.poll() is not None and not predicate()):
                state = "running" if self.popen.poll() is None else f"exited {self.popen.returncode}"
                raise AssertionError(f"probe ({state}): timed out after {timeout_s:.0f} s waiting for {what}\n"
                                     f"{self.log_path.read_text(errors='replace')[-2000:]}")  # fmt: skip
            time.sleep(0.02)

    def outcome(self) -> str:
        """``opened`` or ``refused``: how the router answered this probe's session."""
        found = self.wait(lambda: self._find(lambda e: e["ev"] in ("opened", "refused")),
                          self.open_timeout_s + WAIT_S, "open or refuse")  # fmt: skip
        return str(found[0]["ev"])

    def call(self, op: str, timeout_s: float = WAIT_S, **args: Any) -> tuple[int, dict[str, Any]]:
        """Send one command and wait for the probe's answer: (its ref, the answer)."""
        if self.outcome() != "opened":
            raise AssertionError(f"the probe's session was refused: {self._find(lambda e: e['ev'] == 'refused')}")
        ref = next(self._refs)
        assert self.popen.stdin is not None
        self.popen.stdin.write((json.dumps({"ref": ref, "op": op, **args}) + "\n").encode())
        self.popen.stdin.flush()
        done = self.wait(lambda: self._find(lambda e: e["ev"] == "done" and e["ref"] == ref), timeout_s, op)
        return ref, done[0]

    def subscribe(self, key: str, payloads: bool = False) -> int:
        return self.call("subscribe", key=key, payloads=payloads)[0]

    def watch(self, key: str) -> int:
        return self.call("watch", key=key)[0]

    def put(self, key: str, payload: bytes) -> None:
        self.call("put", key=key, payload=base64.b64encode(payload).decode())

    def get(self, key: str, timeout_s: float = 1.0, payload: bytes | None = None) -> list[bytes]:
        body = base64.b64encode(payload).decode() if payload is not None else ""
        answer = self.call("get", timeout_s=timeout_s + WAIT_S, key=key, payload=body)[1]
        return [base64.b64decode(r) for r in answer["replies"]]

    def queryable(self, key: str, reply: bytes) -> int:
        return self.call("queryable", key=key, payload=base64.b64encode(reply).decode())[0]

    def token(self, key: str) -> int:
        return self.call("token", key=key)[0]

    def close_handle(self, handle: int) -> None:
        self.call("close", handle=handle)

    def samples(self, sub: int, after: float = 0.0) -> list[Sample]:
        """What subscription ``sub`` received (read after ``after``, a monotonic time)."""
        found = self._find(lambda e: e["ev"] == "sample" and e["sub"] == sub and e["at"] > after)
        return [Sample(e["key"], e["digest"], base64.b64decode(e["payload"]) if e["payload"] else None, e["at"])
                for e in found]  # fmt: skip

    def alive(self, sub: int) -> list[tuple[str, bool]]:
        return [(e["key"], e["join"]) for e in self._find(lambda e: e["ev"] == "alive" and e["sub"] == sub)]

    def end_input(self) -> None:
        """Tell the probe to close its session (end of its input); :meth:`close` waits for it."""
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            try:
                self.popen.stdin.close()
            except BrokenPipeError:
                pass

    def close(self) -> None:
        """End the session, then make sure the process is gone."""
        self.end_input()
        try:
            self.popen.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(timeout=5)
        self._err.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
