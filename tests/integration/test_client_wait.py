"""A client pointed at nothing says so, and stops on Ctrl-C or SIGTERM (the real command).

Before: ``scenaug actor --connect tcp/127.0.0.1:<nothing>`` printed nothing and
survived SIGINT and SIGTERM, its main thread blocked inside zenoh's open.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest

from scenaug.common.lifecycle import Status

from .conftest import CLI, free_port, loopback

WAITING = "waiting for the learner at"


def _client(role: str, endpoint: str, tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    ident = ["--actor-id", "a0"] if role == "actor" else []
    argv = [*CLI, role, *ident, "--connect", endpoint, "--run-id", "nobody", "--run-dir", str(tmp_path), *extra]
    # SIGHUP at its default, whatever this test run inherited (a suite started under nohup
    # ignores it, and the child would inherit that): the hang-up test needs a process that hears it.
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))  # fmt: skip


def _first_line_with(proc: subprocess.Popen[str], text: str, timeout_s: float = 60.0) -> str:
    """Read stderr until a line holds ``text`` (the process's own event, no sleeps)."""
    assert proc.stderr is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if text in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no line with {text!r} from the client (rc {proc.poll()})")


@pytest.mark.parametrize(("role", "sig"), [("actor", signal.SIGINT), ("evaluator", signal.SIGTERM)])
def test_a_waiting_client_says_so_and_stops_on_a_signal(role: str, sig: signal.Signals, tmp_path: Path) -> None:
    endpoint = loopback(free_port())
    proc = _client(role, endpoint, tmp_path)
    try:
        line = _first_line_with(proc, WAITING)
        assert endpoint in line and "Ctrl-C" in line
        sent = time.monotonic()
        proc.send_signal(sig)
        rc = proc.wait(timeout=10)
        took = time.monotonic() - sent
    finally:
        proc.kill()
        proc.communicate()
    assert rc == Status.INTERRUPTED
    assert took < 2.0, f"{role} took {took:.1f} s to stop after {sig.name}"


def test_the_wait_is_repeated_and_connect_timeout_makes_it_a_clear_failure(tmp_path: Path) -> None:
    endpoint = loopback(free_port())
    proc = _client("actor", endpoint, tmp_path, "--connect-timeout", "6")
    try:
        _first_line_with(proc, WAITING)
        again = _first_line_with(proc, WAITING)  # the reminder, about 5 s later
        assert "s so far" in again
        rc = proc.wait(timeout=30)
        _, err = proc.communicate()
    finally:
        proc.kill()
    assert rc == Status.USER_ERROR
    errors = [line for line in err.splitlines() if "error:" in line]
    assert errors == [f"scenaug actor: error: no learner answered at {endpoint} within 6 s (--connect-timeout)"]


def test_a_hangup_stops_like_ctrl_c_unless_nohup_ignores_it(tmp_path: Path) -> None:
    """A closed terminal (SIGHUP) is a clean stop; a process started under nohup keeps running."""
    endpoint = loopback(free_port())
    proc = _client("actor", endpoint, tmp_path)
    ignoring = subprocess.Popen(
        [*CLI, "actor", "--actor-id", "a1", "--connect", endpoint, "--run-id", "nobody", "--run-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN),  # what nohup does
    )  # fmt: skip
    try:
        _first_line_with(proc, WAITING)
        _first_line_with(ignoring, WAITING)
        proc.send_signal(signal.SIGHUP)
        ignoring.send_signal(signal.SIGHUP)
        assert proc.wait(timeout=10) == Status.INTERRUPTED
        again = _first_line_with(ignoring, WAITING)  # still there, reminding 5 s later
        assert "s so far" in again and ignoring.poll() is None
    finally:
        for p in (proc, ignoring):
            p.kill()
            p.communicate()
