"""Transport: the small interface every role talks through, and the one way to open it.

The zenoh implementation is imported only when :func:`open_transport` runs, so
that serial runs and unit tests of higher layers never start zenoh's runtime.

    with open_transport(cfg.runtime, "router" if learner else "client", args.zenoh) as transport:
        transport.publish(topics.policy, payload)
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, TextIO

from scenaug.common.config.sections import RuntimeConfig
from scenaug.common.transport.base import (
    DEFAULT_CAPACITY,
    Callback,
    Closeable,
    Handle,
    KeyCallback,
    Mode,
    Publisher,
    QueryHandler,
    Received,
    RequestHandler,
    SampleCallback,
    Subscription,
    Transport,
    TransportError,
)
from scenaug.common.wire.vocabulary import Role

if TYPE_CHECKING:
    from scenaug.common.transport.zenoh import RefusalWatch

__all__ = [
    "DEFAULT_CAPACITY",
    "Callback",
    "Closeable",
    "Handle",
    "KeyCallback",
    "Mode",
    "Publisher",
    "QueryHandler",
    "Received",
    "RequestHandler",
    "SampleCallback",
    "Subscription",
    "Transport",
    "TransportError",
    "open_transport",
    "open_when_reachable",
]


def open_transport(runtime: RuntimeConfig, mode: Mode, overrides: Iterable[str] = ()) -> Transport:
    """A session for one role: a router listening on ``runtime.listen`` (the learner by
    default), else a client of ``runtime.connect``; layered under ``runtime.zenoh_config``
    and the ``--zenoh KEY:VALUE`` overrides."""
    from scenaug.common.transport.zenoh import ZenohTransport

    return ZenohTransport.from_runtime(runtime, mode, overrides)


REMIND_EVERY_S = 5.0
"""How often a client that waits for its router says so again."""


def _say_on(stream: TextIO) -> Callable[[str], None]:
    return lambda line: print(line, file=stream, flush=True)


def open_when_reachable(
    runtime: RuntimeConfig,
    mode: Mode,
    overrides: Iterable[str] = (),
    *,
    stop: threading.Event,
    timeout_s: float | None = None,
    say: Callable[[str], None] | None = None,
    remind_every_s: float = REMIND_EVERY_S,
    peer: str = Role.LEARNER,
) -> Transport | None:
    """:func:`open_transport`, with the wait for a router made visible and interruptible.

    A client's open blocks until its router answers, inside zenoh, where Python
    signal handlers never run: a typo in ``--connect`` used to look like a
    frozen tool that ignored Ctrl-C. Here the open runs in a worker thread;
    the calling thread says "waiting for the learner at ..." after half a
    second, again every ``remind_every_s``, and returns None as soon as
    ``stop`` is set (Ctrl-C, SIGTERM). ``timeout_s`` turns the wait into a
    TransportError naming the endpoint. A router (the learner) opens at once.
    ``peer`` names what is waited for ("waiting for the robot's zenoh router at ...").
    A router that answers and turns the session away (:class:`~scenaug.common.transport.zenoh.RefusalWatch`
    reads zenoh's log for it) ends the wait with a TransportError saying ``authentication
    refused``, instead of zenoh's colored refusal on every retry between "waiting" lines.
    A caller that got None should leave with :func:`~scenaug.common.lifecycle.exit_now`:
    the abandoned open cannot be cancelled and holds the interpreter's teardown.
    """
    if mode == "router":
        return open_transport(runtime, mode, overrides)
    from scenaug.common.transport.zenoh import RefusalWatch

    with RefusalWatch() as watch:
        return _wait_for_open(runtime, mode, overrides, stop, timeout_s, say, remind_every_s, peer, watch)


REFUSALS_TO_FAIL = 2
"""Refused session opens after which the wait ends in an error: a router that answers and
turns the client away twice (about 0.2 s apart) refuses its credentials, which no retry mends."""


def _wait_for_open(
    runtime: RuntimeConfig,
    mode: Mode,
    overrides: Iterable[str],
    stop: threading.Event,
    timeout_s: float | None,
    say: Callable[[str], None] | None,
    remind_every_s: float,
    peer: str,
    watch: RefusalWatch,
) -> Transport | None:
    tell = say or _say_on(sys.stderr)
    opened: list[Transport] = []
    failed: list[BaseException] = []
    done = threading.Event()

    def opener() -> None:
        try:
            opened.append(open_transport(runtime, mode, overrides))
        except BaseException as exc:  # re-raised in the caller's thread
            failed.append(exc)
        finally:
            done.set()

    threading.Thread(target=opener, name="transport-open", daemon=True).start()
    start = time.monotonic()
    next_say = start + 0.5
    while not done.wait(0.05):
        now = time.monotonic()
        if stop.is_set():
            return None
        if watch.refusals >= REFUSALS_TO_FAIL:
            watch.hold_until_exit()  # zenoh's abandoned open retries until the process ends
            raise TransportError(refused_line(runtime, overrides, peer))
        if timeout_s is not None and now - start >= timeout_s:
            raise TransportError(f"no {peer} answered at {runtime.connect} within {timeout_s:g} s (--connect-timeout)")
        if now >= next_say:
            waited = f" ({now - start:.0f} s so far)" if now - start >= remind_every_s else ""
            tell(f"waiting for the {peer} at {runtime.connect}{waited}; Ctrl-C stops")
            next_say = now + remind_every_s
    if failed:
        raise failed[0]
    return opened[0]


def refused_line(runtime: RuntimeConfig, overrides: Iterable[str], peer: str) -> str:
    """The one line for a client whose router turns it away: who it logged in as, and where to look."""
    from scenaug.common.transport.zenoh import auth_user

    user = auth_user(runtime, overrides)
    who = f"user {user!r}" if user else "this client gives no user and password"
    return (f"authentication refused by the router at {runtime.connect} ({who}; the {peer} may be up): check "
            "transport/auth/usrpwd/user and password (--zenoh, --zenoh-config; deploy/README.md, \"Passwords\")")
