"""One source of truth for a run's config: what a joining actor or evaluator may differ in.

The learner serves its config (a :class:`~scenaug.common.wire.messages.RunConfig` on
``scenaug/<run>/config``). A process that joins the run takes it, or brings its own;
either way the learner checks it key by key when it asks to join
(``config/join/<role>/<id>``), and both sides say the same one line on a refusal::

    served = served_config(codec.decode(payload, RunConfig), run_id)  # ConfigError if garbled
    plan = plan_join(served, own)               # own: served + --set, or its own --config
    plan.refusal("actor", "actor-3", run_id)    # the one line, when plan.differences
    cfg = plan.effective()                      # what the process runs with
    plan.overrides                              # recorded in the learner's summary

Every key falls in one :class:`KeyClass` (:func:`key_class`, the most specific entry of
:data:`KEY_CLASSES` wins, and a key no entry names is ``MATCH``, so a new key is safe):

* ``MATCH``: what a joining process reads that shapes what it sends, so a difference is
  refused: the fingerprinted sections (``env``: observation layout, reward, dynamics;
  ``network``: acting with the learner's weights; ``pretrain``: each stage's map), and
  also ``algorithm.name`` (which agent acts: SAC's sampled policy or DDPG_SG's switch
  and OU noise), ``warmup.*`` (the PID guide that drives the first episodes: its
  gains are in every warm-up transition), DDPG_SG's acting keys (noise, switch
  schedule, obstacle-avoidance threshold: its registry line's ``acting_keys``), ``validation.*``, ``eval.*`` and ``train.eval_interval``
  (what and when the evaluator scores; ``best.pt`` is chosen on it) and ``train.seed``
  (the root of every actor's random streams: the run is reproducible from it), and
  ``runtime.lockstep`` (an actor that does not wait for each batch's policy version would
  make a deterministic run timing-dependent again).
* ``OVERRIDE``: meant to differ per process, kept and recorded: ``augment.*`` (a mixed
  fleet; every transition carries its rho), ``runtime.worlds_per_actor``,
  ``runtime.transition_batch`` and ``runtime.unacked_max_rows`` (this host's CPU,
  link and memory: what it holds until the learner acknowledges it).
* ``HOST``: where this process runs and what it shows, never compared nor recorded:
  ``runtime.listen``/``connect``/``zenoh_config``, ``monitor.*``, ``train.run_dir``
  and ``train.run_id``.
* ``LEARNER``: read only by the learner, or the learner's to decide (``limiter.credit_batch``
  sizes an actor's first window until the learner's grants arrive; ``runtime.max_message_bytes``
  bounds the learner's weights): the learner's value is used and a different one is
  named once as ignored: ``name``, ``sac.*``, the rest of ``ddpg.*``, ``replay.*``,
  ``schedule.*``, ``limiter.*``, the budget and checkpoint cadence, the learner's runtime.

The per-batch fingerprint (:func:`~scenaug.common.runs.config_fingerprint`) still guards
the fingerprinted sections on every transition; the join is what checks the rest.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import Enum
from typing import Any, NamedTuple

from scenaug.common.config.method import algorithms
from scenaug.common.config.sections import Config, load_config, to_dict
from scenaug.common.errors import ConfigError
from scenaug.common.runs import config_fingerprint
from scenaug.common.config.typed import flatten, unflatten
from scenaug.common.wire.messages import MAX_TEXT_CHARS, ConfigValue, RunConfig


class KeyClass(str, Enum):
    """What a joining process may do with one config key (the module docstring says why)."""

    MATCH = "match"
    OVERRIDE = "override"
    HOST = "host"
    LEARNER = "learner"  # vocabulary: a key class (keys only the learner sets), named like the role


_LEARNER_RUNTIME = ("publish_every_updates", "checkpoint_period_s", "max_checkpoint_failures", "max_message_bytes")

KEY_CLASSES: dict[str, KeyClass] = {
    **dict.fromkeys(("env.", "network.", "pretrain.", "algorithm.", "warmup.", "validation.", "eval."), KeyClass.MATCH),
    **dict.fromkeys(("train.seed", "train.eval_interval", "runtime.lockstep"), KeyClass.MATCH),
    **dict.fromkeys((key for spec in algorithms().values() for key in spec.acting_keys), KeyClass.MATCH),
    **dict.fromkeys(("augment.", "runtime.worlds_per_actor", "runtime.transition_batch", "runtime.unacked_max_rows"),
                    KeyClass.OVERRIDE),  # fmt: skip
    **dict.fromkeys(("runtime.listen", "runtime.connect", "runtime.zenoh_config", "monitor."), KeyClass.HOST),
    **dict.fromkeys(("train.run_dir", "train.run_id"), KeyClass.HOST),
    **dict.fromkeys(("name", "sac.", "ddpg.", "replay.", "schedule.", "limiter."), KeyClass.LEARNER),
    **dict.fromkeys(("train.steps", "train.checkpoint_interval", "train.snapshot_interval"), KeyClass.LEARNER),
    **dict.fromkeys((f"runtime.{k}" for k in _LEARNER_RUNTIME), KeyClass.LEARNER),
}
"""Exact keys and ``section.`` prefixes; an exact key beats its section."""


def key_class(key: str) -> KeyClass:
    """The class of one flat key (``env.reward``); MATCH for a key no entry names.

    >>> key_class("env.reward"), key_class("augment.max_scale"), key_class("ddpg.ou_sigma"), key_class("ddpg.tau")
    (<KeyClass.MATCH: 'match'>, <KeyClass.OVERRIDE: 'override'>, <KeyClass.MATCH: 'match'>, <KeyClass.LEARNER: 'learner'>)
    """
    if key in KEY_CLASSES:
        return KEY_CLASSES[key]
    section = key.split(".", 1)[0] + "."
    return KEY_CLASSES.get(section, KeyClass.MATCH)


def flat_values(cfg: Config) -> dict[str, ConfigValue]:
    """Every key of ``cfg`` in ``--set`` spelling (what the config messages carry)."""
    return flatten(to_dict(cfg))


def config_from_values(values: dict[str, Any], what: str) -> Config:
    """A Config from flat values, every key and value validated; ConfigError naming ``what``."""
    try:
        return load_config(unflatten(dict(values)))
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None


def run_config_message(cfg: Config) -> RunConfig:
    """What the learner serves on ``config``."""
    return RunConfig(fingerprint=config_fingerprint(cfg), values=flat_values(cfg))


def served_config(msg: RunConfig, run_id: str) -> Config:
    """The learner's config from its reply; ConfigError (one line) if it does not build or
    its fingerprint is not its config's (a garbled or forged reply: nothing runs on it)."""
    what = f"the config served for run {run_id}"
    cfg = config_from_values(msg.values, what)
    if config_fingerprint(cfg) != msg.fingerprint:
        raise ConfigError(f"{what}: fingerprint {msg.fingerprint!r} is not its config's ({config_fingerprint(cfg)!r})")
    return cfg


def host_defaults(served: Config) -> dict[str, ConfigValue]:
    """``served`` with its HOST keys at their defaults: the base of a process that brings no
    ``--config`` (the learner's endpoint, zenoh file and rerun sink are the learner's host's)."""
    defaults = flat_values(Config())
    return {k: defaults[k] if key_class(k) is KeyClass.HOST else v for k, v in flat_values(served).items()}


class Difference(NamedTuple):
    """A MATCH key on which a joining process differs from the learner."""

    key: str
    learner: ConfigValue
    joiner: ConfigValue

    def text(self, sender: str) -> str:
        """``env.reward: "sparse" (learner) vs "dense" (actor-3)``, cut to fit a message."""
        line = f"{self.key}: {json.dumps(self.learner)} (learner) vs {json.dumps(self.joiner)} ({sender})"
        return line[:MAX_TEXT_CHARS]


@dataclass(frozen=True)
class JoinPlan:
    """How a joining process's config compares with the learner's (:func:`plan_join`)."""

    learner: dict[str, ConfigValue]
    joiner: dict[str, ConfigValue]
    differences: tuple[Difference, ...]
    """MATCH keys that differ: the join is refused."""
    overrides: dict[str, ConfigValue]
    """OVERRIDE keys that differ, with the joiner's values: kept, and recorded by the learner."""
    ignored: tuple[str, ...]
    """LEARNER keys where the joiner gave another value: the learner's is used."""

    @property
    def accepted(self) -> bool:
        return not self.differences

    def effective(self) -> Config:
        """The learner's config with the joiner's OVERRIDE and HOST keys (validated together)."""
        own = (KeyClass.OVERRIDE, KeyClass.HOST)
        values = {k: self.joiner[k] if key_class(k) in own else v for k, v in self.learner.items()}
        return config_from_values(values, "the learner's config with this process's own keys")

    def texts(self, sender: str) -> tuple[str, ...]:
        return tuple(d.text(sender) for d in self.differences)

    def describe_overrides(self) -> str:
        """``augment.max_scale=2.5 (learner 3.0)``, or "none"."""
        shown = [f"{k}={json.dumps(v)} (learner {json.dumps(self.learner[k])})" for k, v in self.overrides.items()]
        return ", ".join(shown) or "none"


def plan_join(learner: Config, joiner: Config) -> JoinPlan:
    """Compare every key of the two configs by its :class:`KeyClass`.

    >>> plan = plan_join(load_config("sac_saug"), load_config("sac_saug", ["augment.max_scale=2.5"]))
    >>> plan.accepted, plan.overrides
    (True, {'augment.max_scale': 2.5})
    >>> plan_join(load_config("sac_saug"), load_config("sac_dr", ["augment.enabled=true"])).texts("a3")
    ('env.reward: "sparse" (learner) vs "dense" (a3)',)
    """
    ours, theirs = flat_values(learner), flat_values(joiner)
    differences, overrides, ignored = [], {}, []
    for key, value in ours.items():
        other = theirs[key]
        if other == value:  # typed by the same schema; 3 == 3.0 for a float key given as 3
            continue
        kind = key_class(key)
        if kind is KeyClass.MATCH:
            differences.append(Difference(key, value, other))
        elif kind is KeyClass.OVERRIDE:
            overrides[key] = other
        elif kind is KeyClass.LEARNER:
            ignored.append(key)
    return JoinPlan(ours, theirs, tuple(differences), overrides, tuple(ignored))


def admission_line(role: str, sender: str, run_id: str, text: str) -> str:
    """The one line both sides print when an incarnation is not admitted (its config was
    accepted; :mod:`scenaug.learner.fleet.admission` says why one is refused)."""
    return f"{role} {sender} not admitted by the learner of run {run_id}: {text}"


def refusal_line(role: str, sender: str, run_id: str, texts: tuple[str, ...]) -> str:
    """The one line both sides print when a join is refused (the learner logs it; the
    joining process exits with it)."""
    return (
        f"{role} {sender} refused by the learner of run {run_id}: its config differs in keys that change "
        f"the data: {'; '.join(texts)}; start it with only --connect and --run-id to use the learner's config"
    )
