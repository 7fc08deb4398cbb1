"""Config sections of the process around the learning: the rate limiter, the distributed
runtime (transport, batching, publishing, supervision) and the monitor. Re-exported by
:mod:`scenaug.common.config.sections`, which groups every section in
:class:`~scenaug.common.config.Config`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from scenaug.common.config.typed import check as _check
from scenaug.common.config.typed import check_choices

RerunSink = Literal["off", "save", "spawn", "connect", "serve"]

IP_PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws")
"""zenoh's link protocols whose address is ``<host>:<port>``."""
PATH_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
"""zenoh's other link protocols (a path or a device: not checked further here)."""


def endpoint_problem(endpoint: str) -> str | None:
    """What is wrong with a zenoh endpoint (``<protocol>/<address>[?<metadata>][#<config>]``),
    or None. Checked with the config, so that ``--listen foo:bar`` is one line naming the
    flag's value and the expected form, not zenoh's ``Json5Err(Message {...})`` from
    deep inside the session open, after the run directory was made.

        >>> endpoint_problem("tcp/127.0.0.1:7447") is None, endpoint_problem("tls/[::1]:7447") is None
        (True, True)
        >>> endpoint_problem("foo:bar")
        'no protocol: expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447'
        >>> endpoint_problem("tcp/localhost")
        "no port in 'localhost': expected <host>:<port>, e.g. tcp/127.0.0.1:7447"
    """
    protocol, slash, rest = endpoint.partition("/")
    if not slash or not protocol:
        return "no protocol: expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447"
    if protocol in PATH_PROTOCOLS:
        return None if rest else f"no address after {protocol}/"
    if protocol not in IP_PROTOCOLS:
        return f"unknown protocol {protocol!r}: one of {', '.join(IP_PROTOCOLS + PATH_PROTOCOLS)}"
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host, colon, port = address.rpartition(":")
    if not colon:
        return f"no port in {address!r}: expected <host>:<port>, e.g. {protocol}/127.0.0.1:7447"
    if not host or host == "[]":
        return f"no host in {address!r}: expected <host>:<port>, e.g. {protocol}/127.0.0.1:{port or 7447}"
    if ":" in host and not (host.startswith("[") and host.endswith("]")):
        return f"IPv6 host in {address!r} without brackets: write {protocol}/[{host}]:{port}"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"port {port!r} in {address!r}: expected a number from 0 to 65535"
    return None


@dataclass(frozen=True)
class LimiterConfig:
    """Reverb-style rate limiter on updates per inserted transition."""

    target_ratio: float = 1.0
    """Target updates per inserted transition (the paper's one update per env step)."""
    tolerance: float = 500.0
    """Allowed drift, in updates, before one side waits for the other."""
    credit_batch: int = 64
    """Credit is granted to actors in chunks of this many transitions."""
    max_incarnations: int = 64
    """Actor incarnations the learner admits at once (live, or gone less than
    ``forget_after_s`` ago); a join beyond is refused until one goes. Each actor id has
    at most one live incarnation (a second process with that id is refused), and under
    ``scenaug secure-router`` an account is one actor id, so this bounds the fleet (the
    shipped router's shared ``actor`` account) and everything the learner keeps per identity."""
    idle_credit_s: float = 10.0
    """Credit an incarnation holds and has not used for this long stops counting against
    the insert cap, so a live actor that never sends cannot stop the others' grants."""
    forget_after_s: float = 300.0
    """An admitted incarnation whose token has been gone this long is forgotten: its key, credit
    and exactly-once state go (its counts stay in the totals); it would have to join again."""

    def __post_init__(self) -> None:
        _check(self.target_ratio > 0, "limiter.target_ratio", "must be > 0", self.target_ratio)
        _check(self.tolerance >= 0, "limiter.tolerance", "must be >= 0", self.tolerance)
        _check(self.credit_batch > 0, "limiter.credit_batch", "must be > 0", self.credit_batch)
        _check(self.max_incarnations > 0, "limiter.max_incarnations", "must be > 0", self.max_incarnations)
        _check(self.idle_credit_s > 0, "limiter.idle_credit_s", "must be > 0", self.idle_credit_s)
        _check(self.forget_after_s > 0, "limiter.forget_after_s", "must be > 0", self.forget_after_s)


@dataclass(frozen=True)
class RuntimeConfig:
    """Distributed runtime: transport, batching, publishing, supervision."""

    listen: str = "tcp/127.0.0.1:7447"
    """The learner's router endpoint."""
    connect: str = "tcp/127.0.0.1:7447"
    """Where actors and the evaluator connect."""
    zenoh_config: str = ""
    """Optional zenoh JSON5 config file layered under the fields above."""
    transition_batch: int = 32
    """Transitions per message from an actor."""
    publish_every_updates: int = 50
    """Broadcast policy weights every this many learner updates."""
    worlds_per_actor: int = 1
    checkpoint_period_s: float = 120.0
    max_checkpoint_failures: int = 0
    """Stop the learner cleanly (summary written, exit 1) after this many consecutive
    failed checkpoint writes (a full or failing disk); 0 keeps training and retrying."""
    max_message_bytes: int = 16 * 1024 * 1024
    unacked_max_rows: int = 16_384
    """Sent transitions an actor keeps until the learner acknowledges them as persisted, to
    resend them to a restarted learner; when full the actor waits, it never drops one
    (314 bytes a transition with the 34-value observation: 5 MB at the default)."""

    def __post_init__(self) -> None:
        for key, flag, endpoint in (("listen", "--listen", self.listen), ("connect", "--connect", self.connect)):
            problem = endpoint_problem(endpoint)
            _check(problem is None, f"runtime.{key} ({flag}) {endpoint!r}", f"not a zenoh endpoint: {problem}")
        _check(self.unacked_max_rows > 0, "runtime.unacked_max_rows", "must be > 0", self.unacked_max_rows)
        _check(self.transition_batch > 0, "runtime.transition_batch", "must be > 0", self.transition_batch)
        _check(self.publish_every_updates > 0, "runtime.publish_every_updates", "must be > 0", self.publish_every_updates)
        _check(self.worlds_per_actor > 0, "runtime.worlds_per_actor", "must be > 0", self.worlds_per_actor)
        _check(self.checkpoint_period_s > 0, "runtime.checkpoint_period_s", "must be > 0", self.checkpoint_period_s)
        _check(
            self.max_checkpoint_failures >= 0, "runtime.max_checkpoint_failures", "must be >= 0",
            self.max_checkpoint_failures,
        )
        _check(self.max_message_bytes > 0, "runtime.max_message_bytes", "must be > 0", self.max_message_bytes)


@dataclass(frozen=True)
class MonitorConfig:
    rerun: RerunSink = "off"
    rerun_url: str = ""
    """Viewer or gRPC URL for rerun = 'connect'."""
    world_view_every_steps: int = 50
    """Subsample the live world view so logging stays under 5% of actor steps/s."""

    def __post_init__(self) -> None:
        check_choices(self, "monitor.")
        _check(self.world_view_every_steps > 0, "monitor.world_view_every_steps", "must be > 0", self.world_view_every_steps)
