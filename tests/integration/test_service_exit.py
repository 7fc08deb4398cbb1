"""A service whose run is over leaves without the interpreter's teardown (deploy/cli.py ``console``).

Finalizing torch and zenoh's runtime after ``learner done`` took 1.3 s on an idle box and more
than ``scenaug launch``'s 4.5 s grace on a loaded one: a clean stop was reported as ``learner did
not stop within 4.5 s: killing it`` and SIGKILLed. A sim-robot once aborted (-6, SIGABRT) in
zenoh's teardown on Ctrl-C. How long a teardown takes depends on the load, so this checks what
does not: whether it runs at all (an ``atexit`` hook, which only the interpreter's teardown calls).
The real launch's Ctrl-C is tests/integration/test_launch_reports.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import free_port, loopback, wait_for

TEARDOWN = "the interpreter's teardown ran"
SCRIPT = (
    "import atexit\n"
    f"atexit.register(lambda: print({TEARDOWN!r}, flush=True))\n"
    "from scenaug.deploy.cli import console\n"
    "console()\n"
)
"""The ``scenaug`` script's entry point, with a hook that says so if the interpreter tears down."""


@pytest.mark.parametrize("role", ["learner", "sim-robot"])
def test_a_stopped_service_skips_the_interpreters_teardown(role: str, tmp_path: Path) -> None:
    ep = loopback(free_port())
    argv, ready, done, sig = {
        "learner": (["learner", "--listen", ep, "--steps", "0", "--run-dir", str(tmp_path), "--run-id", "t"],
                    "learner for run t", "learner done", signal.SIGTERM),  # as the launcher stops it
        "sim-robot": (["sim-robot", "--map", "env3", "--listen", ep], "sim robot at", "sim robot stopped",
                      signal.SIGINT),  # Ctrl-C, as on a desk
    }[role]  # fmt: skip
    log_path = tmp_path / f"{role}.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-c", SCRIPT, *argv], stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
        try:
            wait_for(lambda: ready in log_path.read_text(errors="replace"), 120, f"{role} to start")
            proc.send_signal(sig)
            code = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
    out = log_path.read_text(errors="replace")
    assert code == 130 and done in out, out[-3000:]  # a clean stop, fully done
    assert TEARDOWN not in out, out[-3000:]
