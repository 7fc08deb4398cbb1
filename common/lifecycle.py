"""Process lifecycle shared by every role: stop signals and exit statuses.

Each entry point calls :func:`install_stop_handlers` once; SIGINT and SIGTERM
then set one :class:`threading.Event` that every loop checks, so shutdown runs
in order (stop producing, flush, undeclare, close) instead of dying mid-write.
A second signal exits at once for a user who really wants out.
"""

from __future__ import annotations

import ctypes
import enum
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType

log = logging.getLogger(__name__)


class Status(enum.IntEnum):
    """Exit status of a role's ``run()``; also its process exit code."""

    SUCCESS = 0
    FAILURE = 1
    USER_ERROR = 2
    """A config or input error (a ScenaugError, printed as one line): a restart cannot fix it."""
    INTERRUPTED = 130


def install_stop_handlers(stop: threading.Event | None = None) -> threading.Event:
    """Route SIGINT/SIGTERM (and SIGHUP, unless ignored) to ``stop``; a second signal exits immediately."""
    event = stop or threading.Event()

    def handler(signum: int, _frame: FrameType | None) -> None:
        if event.is_set():
            log.warning("second %s: exiting now", signal.Signals(signum).name)
            os._exit(int(Status.INTERRUPTED))
        log.info("%s received: stopping", signal.Signals(signum).name)
        event.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    # A closed terminal (SIGHUP) stops the run as cleanly as Ctrl-C, reports included;
    # under nohup (SIGHUP ignored) it stays ignored, as the user asked.
    if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
        signal.signal(signal.SIGHUP, handler)
    return event


def exit_now(code: int) -> None:
    """Leave at once, after flushing the logs: a zenoh open that never reached its
    router cannot be cancelled, and tearing the interpreter down around it takes
    seconds. For a caller that stopped while waiting and has nothing left to save
    (``transport.open_when_reachable`` returned None)."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _load_prctl() -> Callable[..., int] | None:
    try:
        prctl: Callable[..., int] = ctypes.CDLL("libc.so.6", use_errno=True).prctl
        return prctl
    except (OSError, AttributeError):  # pragma: no cover - non-Linux
        return None


# Looked up once in the parent: a child between fork and exec must not import
# or dlopen anything (other threads may have held the locks that needs).
_PRCTL = _load_prctl()
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> None:
    """In a freshly forked child: ask Linux to send ``sig`` when the parent exits,
    so a SIGKILLed launcher leaves no orphans; exit at once if it already has."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(int(Status.INTERRUPTED))
