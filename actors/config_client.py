"""An actor's or evaluator's side of the served config: fetch the learner's, then join with it.

The role's body calls it first, before it builds anything from the config::

    cfg = join_run(ctx, args, Role.ACTOR, args.actor_id)   # None: stopped while waiting
    service = ActorService(cfg, ...)

1. ask ``config`` for the learner's :class:`~scenaug.common.wire.messages.RunConfig`
   and build it (:func:`~scenaug.common.config.served.served_config`: a garbled,
   hostile or forged reply is one ConfigError line, and nothing runs on it);
2. make this process's own config. **No --config given** is
   :func:`~scenaug.common.config.cli_options.given_preset` false (``--config`` left at its
   :class:`~scenaug.common.config.cli_options.DefaultPreset`): the own config is then the
   learner's (its HOST keys, e.g. the learner's endpoint and rerun sink, at their
   defaults) with this command line's ``--set`` and flags on top. With ``--config``, it
   is that config with ``--set`` and flags, as the shell loaded it;
3. ask ``config/join/<role>/<id>`` with it (a ConfigJoin); the learner compares it
   key by key, logs the outcome and answers a JoinVerdict. A refusal is the one line
   both sides print (a ConfigError here: exit 2);
4. run with the learner's config plus this process's own per-process and host keys
   (:meth:`~scenaug.common.config.served.JoinPlan.effective`), and say so in one line.

Each wait for the learner is said after half a second and every few seconds, ends on
Ctrl-C (None), and ``--connect-timeout`` bounds it as it bounds the wait for the router.

An actor then joins once more per incarnation, holding its liveliness token, to be admitted
(:func:`admit`, :mod:`scenaug.learner.fleet.admission`): the verdict carries the key its batches
are signed with. A refusal marked ``retry`` (its id is alive: an old process whose token the
zenoh lease has not yet ended, after a crash) is asked again for up to :data:`ADMIT_WAIT_S`;
any other refusal, or the wait running out, is the learner's one line (a ConfigError: exit 2).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Callable
from typing import TypeVar

from scenaug.common.config.sections import Config, load_config
from scenaug.common.errors import ConfigError, SchemaError
from scenaug.common.maps.catalog import check_maps
from scenaug.common.config.cli_options import explicit_overrides, given_preset
from scenaug.common.runs import Identity, config_fingerprint
from scenaug.common.config.served import (
    JoinPlan, admission_line, flat_values, host_defaults, plan_join, refusal_line, served_config,
)  # fmt: skip
from scenaug.common.shell import RoleContext
from scenaug.common.stages import Stages
from scenaug.common.transport import REMIND_EVERY_S, Transport, TransportError
from scenaug.common.config.typed import unflatten
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import MAC_KEY_BYTES, ConfigJoin, JoinVerdict, Message, RunConfig
from scenaug.common.wire.topics import Topics
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.join")
M = TypeVar("M", bound=Message)
QUERY_TIMEOUT_S = 1.0
"""How long one query waits for the learner's answer (it answers at once when it is there)."""
RETRY_S = 0.2
ADMIT_WAIT_S = 20.0
"""How long an actor whose id is alive waits to be admitted: past the zenoh lease (10 s by
default), after which the token of a crashed or partitioned process with that id is gone."""
ADMIT_RETRY_S = 0.5


class LearnerQueries:
    """Queries to the run's learner, repeated until it answers, Ctrl-C, or ``timeout_s``."""

    def __init__(
        self, transport: Transport, topics: Topics, endpoint: str, stop: threading.Event,
        timeout_s: float | None = None, say: Callable[[str], None] | None = None,
    ) -> None:  # fmt: skip
        self.transport, self.topics, self.endpoint, self.stop = transport, topics, endpoint, stop
        self.timeout_s = timeout_s
        self.say = say or (lambda line: print(line, file=sys.stderr, flush=True))

    def ask(self, key: str, payload: bytes | None, waiting_for: str) -> bytes | None:
        """The learner's answer on ``key``; None once stopped. (Its queryables are complete,
        so zenoh asks one of them: one learner per run.)"""
        start = time.monotonic()
        next_say = start + 0.5
        while not self.stop.is_set():
            replies = self.transport.get(key, timeout_s=QUERY_TIMEOUT_S, payload=payload)
            if replies:
                return replies[0]
            now = time.monotonic()
            if self.timeout_s is not None and now - start >= self.timeout_s:
                raise TransportError(
                    f"no learner of run {self.topics.run_id} answered at {self.endpoint} within "
                    f"{self.timeout_s:g} s (--connect-timeout)"
                )
            if now >= next_say:
                waited = f" ({now - start:.0f} s so far)" if now - start >= REMIND_EVERY_S else ""
                self.say(f"waiting for the learner of run {self.topics.run_id} at {self.endpoint} {waiting_for}"
                         f"{waited}; Ctrl-C stops")  # fmt: skip
                next_say = now + REMIND_EVERY_S
            self.stop.wait(RETRY_S)
        return None


def decode_reply(codec: Codec, payload: bytes, expected: type[M], what: str) -> M:
    """A reply as its message type, or one ConfigError line naming ``what`` was garbled."""
    try:
        return codec.decode(payload, expected)
    except SchemaError as err:
        raise ConfigError(f"{what}: not a valid {expected.__name__} ({err})") from None


def own_config(served: Config, args: argparse.Namespace, shell_cfg: Config) -> Config:
    """This process's own config: the shell's with ``--config``, else the learner's with
    this command line's ``--set`` and flags (see the module docstring)."""
    if given_preset(args):
        return shell_cfg
    return load_config(unflatten(host_defaults(served)), explicit_overrides(args))


def join_run(ctx: RoleContext, args: argparse.Namespace, role: Role, sender_id: str) -> Config | None:
    """Fetch the learner's config, join with this process's own, return what to run with
    (None: stopped while waiting)."""
    run_id = ctx.paths.run_id
    codec = Codec(max_bytes=ctx.cfg.runtime.max_message_bytes)
    queries = LearnerQueries(ctx.network, Topics(run_id), ctx.cfg.runtime.connect, ctx.stop, getattr(args, "connect_timeout", None))
    served = fetch_served(queries, codec)
    if served is None:
        return None
    own = own_config(served, args, ctx.cfg)
    plan = plan_join(served, own)
    request = ConfigJoin(source=str(args.config) if given_preset(args) else "", values=flat_values(own))
    verdict = ask_to_join(queries, codec, request, role, sender_id, config_fingerprint(served))
    if verdict is None:
        return None
    texts = verdict.differences or plan.texts(sender_id)
    if texts:  # the learner refused (or accepted a config this process differs in: trust neither)
        raise ConfigError(refusal_line(role.value, sender_id, run_id, texts))
    cfg = plan.effective()
    check_maps([stage.map for stage in Stages.from_config(cfg)], cfg.env.robot_radius_m)  # a map path is per host
    log.info("%s", describe(plan, served, args))
    return cfg


def fetch_served(queries: LearnerQueries, codec: Codec) -> Config | None:
    """The learner's config, built and checked against its fingerprint (ConfigError if not)."""
    run_id = queries.topics.run_id
    reply = queries.ask(queries.topics.config, None, "to serve its config")
    if reply is None:
        return None
    return served_config(decode_reply(codec, reply, RunConfig, f"the config served for run {run_id}"), run_id)


def ask_to_join(
    queries: LearnerQueries, codec: Codec, request: ConfigJoin, role: Role, sender_id: str, fingerprint: str
) -> JoinVerdict | None:
    """The learner's verdict on ``request``; ConfigError if it is garbled or for another config."""
    what = f"the learner's answer to the join of run {queries.topics.run_id}"
    key = queries.topics.config_join(role.value, sender_id)
    reply = queries.ask(key, codec.encode(request), "to answer its join request")
    if reply is None:
        return None
    verdict = decode_reply(codec, reply, JoinVerdict, what)
    if verdict.fingerprint != fingerprint:
        raise ConfigError(f"{what}: fingerprint {verdict.fingerprint!r} is not its served config's ({fingerprint!r})")
    return verdict


def admit(queries: LearnerQueries, codec: Codec, cfg: Config, identity: Identity, wait_s: float = ADMIT_WAIT_S) -> bytes | None:
    """The batch key of ``identity``, admitted by the learner (its token must be held);
    None once stopped; ConfigError with the learner's line if it refuses (see the module docstring)."""
    run_id = queries.topics.run_id
    key = queries.topics.config_join(Role.ACTOR, identity.actor_id)
    request = codec.encode(ConfigJoin(source="", values=flat_values(cfg), tag=identity.public.tag))
    what = f"the learner's answer to the admission of actor {identity.actor_id} in run {run_id}"
    deadline = time.monotonic() + wait_s
    said = ""
    while True:
        reply = queries.ask(key, request, "to admit this actor")
        if reply is None:
            return None
        verdict = decode_reply(codec, reply, JoinVerdict, what)
        if verdict.fingerprint != config_fingerprint(cfg):
            raise ConfigError(f"{what}: fingerprint {verdict.fingerprint!r} is not this actor's ({config_fingerprint(cfg)!r})")
        if verdict.accepted:
            batch_key = bytes.fromhex(verdict.batch_key)
            if len(batch_key) != MAC_KEY_BYTES:
                raise ConfigError(f"{what}: a batch key of {len(batch_key)} bytes, not {MAC_KEY_BYTES}")
            return batch_key
        line = admission_line(Role.ACTOR, identity.actor_id, run_id, "; ".join(verdict.differences))
        if not verdict.retry or time.monotonic() >= deadline:
            raise ConfigError(line)
        if line != said and "token" not in line:
            log.warning("%s; asking again for up to %g s", line, wait_s)
            said = line
        if queries.stop.wait(ADMIT_RETRY_S):
            return None


def describe(plan: JoinPlan, served: Config, args: argparse.Namespace) -> str:
    """``using the learner's config (sac_saug, fingerprint 1f...)``, and this process's own keys."""
    line = f"the learner's config ({served.name}, fingerprint {config_fingerprint(served)})"
    line = f"its --config {args.config} matches {line}" if given_preset(args) else f"using {line}"
    if plan.overrides:
        line += f"; per-process overrides: {plan.describe_overrides()}"
    if plan.ignored:
        line += f"; the learner's values used for {', '.join(plan.ignored)}"
    return line
