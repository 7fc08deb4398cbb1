"""Transport: the small interface every role talks through, and its two implementations.

``LocalTransport`` (in-process) is importable without touching zenoh; the zenoh
names are loaded on first use so that serial runs and unit tests of higher
layers never start zenoh's runtime.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from scenaug.common.transport.base import (
    DEFAULT_CAPACITY,
    Callback,
    Closeable,
    Handle,
    KeyCallback,
    LocalBus,
    LocalTransport,
    Publisher,
    QueryHandler,
    Received,
    Subscription,
    Transport,
    TransportError,
)

if TYPE_CHECKING:
    from scenaug.common.transport.zenoh import ZenohTransport, make_zenoh_config

__all__ = [
    "DEFAULT_CAPACITY",
    "Callback",
    "Closeable",
    "Handle",
    "KeyCallback",
    "LocalBus",
    "LocalTransport",
    "Publisher",
    "QueryHandler",
    "Received",
    "Subscription",
    "Transport",
    "TransportError",
    "ZenohTransport",
    "make_zenoh_config",
]


def __getattr__(name: str) -> Any:
    if name in ("ZenohTransport", "make_zenoh_config"):
        from scenaug.common.transport import zenoh as _zenoh

        return getattr(_zenoh, name)
    raise AttributeError(name)
