"""Transport: the small interface every role talks through, and the one way to open it.

The zenoh implementation is imported only when :func:`open_transport` runs, so
that serial runs and unit tests of higher layers never start zenoh's runtime.

    with open_transport(cfg.runtime, "router" if learner else "client", args.zenoh) as transport:
        transport.publish(topics.policy, payload)
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

from scenaug.common.config import RuntimeConfig
from scenaug.common.transport.base import (
    DEFAULT_CAPACITY,
    Callback,
    Closeable,
    Handle,
    KeyCallback,
    Publisher,
    QueryHandler,
    Received,
    Subscription,
    Transport,
    TransportError,
)

Mode = Literal["router", "client", "peer"]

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
    "Subscription",
    "Transport",
    "TransportError",
    "open_transport",
]


def open_transport(runtime: RuntimeConfig, mode: Mode, overrides: Iterable[str] = ()) -> Transport:
    """A session for one role: a router listening on ``runtime.listen`` (the learner by
    default), else a client of ``runtime.connect``; layered under ``runtime.zenoh_config``
    and the ``--zenoh KEY:VALUE`` overrides."""
    from scenaug.common.transport.zenoh import ZenohTransport

    return ZenohTransport.from_runtime(runtime, mode, overrides)
