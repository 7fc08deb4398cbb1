"""The wire schema: typed messages, validated on construction (where they are received).

Every message is a frozen dataclass with a ``schema_version``; the codec in
:mod:`scenaug.common.wire.codec` turns them into one msgpack map
each, with arrays as ``[dtype, shape, raw little-endian bytes]``. Nothing is
pickled, so a hostile payload can at worst be rejected, never executed.

The codec builds every received message through its constructor, which checks it.
An actor builds its :class:`TransitionBatch` with :meth:`TransitionBatch.trusted`
instead, so a transition is checked once, by the receiver whose checks protect it,
not also on every send; the other messages are small, checking them twice costs nothing.

Every received payload is validated whole before anything is returned: wrong
version, type, field set, dtype, shape, a NaN or infinity, an oversized or a garbage
payload raise :class:`MessageError` (a :class:`~scenaug.common.errors.SchemaError`)
whose ``reason`` says which rule failed and whose message names the field. The
learner counts rejections per sender with :class:`~scenaug.common.wire.codec.RejectionCounter`.

The served config's three messages (a run's config, a join request and the verdict) are
at the end. Config values travel flat, in ``--set`` spelling (``{"env.reward": "sparse", ...}``);
the wire checks their shape (keys, scalar types, finite floats, printable text), and
:mod:`scenaug.common.config.served` whether they make a Config::

    learner:  config             -> RunConfig(fingerprint, values)
    actor:    config/join/<role>/<id>, payload ConfigJoin(values, source, tag)
    learner:  -> JoinVerdict(accepted, fingerprint, differences, batch_key, retry)

An actor joins twice: once to learn the config it runs with (``tag`` empty), then once per
incarnation, holding its liveliness token, to be admitted (``tag``: its incarnation tag). The
admission's verdict carries the incarnation's ``batch_key``; a query's reply goes only to the
querier, so nobody else who listens on the run's keys learns it (tests/integration/test_admission.py).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

import hashlib
import hmac

import numpy as np
import numpy.typing as npt

from scenaug.common.wire.checks import (
    MAX_INCARNATION_CHARS,
    MAX_METRIC_NAME_CHARS,
    MAX_SEQ,
    MessageError,
    Reason,
    check_array,
    check_bool,
    check_config_values,
    check_float,
    check_id,
    check_int,
    check_str,
    check_tensors,
    check_text,
    check_verdict,
)
from scenaug.common.wire.columns import COLUMNS, F32, FloatArray, IntArray, TransitionColumns
from scenaug.common.wire.vocabulary import OUTCOMES, ROLES, Controller

SCHEMA_VERSION = 8
"""Bump on any incompatible change; receivers reject every other version.
2: position-based credit keyed by incarnation tags; config fingerprints.
3: transitions carry the controller that chose them.
4: Control carries the run's ``stage`` (SAC_PreT: actors move to the next stage's map).
5: EvalResult carries the validation suite's scores (best.pt is chosen on
them, never on the test tasks), so an old evaluator cannot feed selection.
6: Control acknowledges, per incarnation tag, the transitions the learner has on disk
(``acked``); actors keep and resend the rest, and nothing else could release them.
7: the served config, one source of truth for a run's config (RunConfig, ConfigJoin, JoinVerdict:
below).
8: a join admits one incarnation: ConfigJoin carries its ``tag``, JoinVerdict the ``batch_key``
it receives (and ``retry``: refused for now, its id is alive), and every TransitionBatch a ``mac``,
the HMAC of its whole content under that key, so that nobody who reads it can forge another."""


F64 = np.dtype("<f8")
MAC_KEY_BYTES = 32
"""Length of an incarnation's batch key (HMAC-SHA256)."""
MAX_STAGE = 255
"""Control.stage's bound; a receiver also checks it against its own config's stages."""
MetricValue = float | int | str | bool


@dataclass(frozen=True, kw_only=True)
class Message:
    """Base of the wire messages; ``WIRE_KINDS`` maps each field to its wire encoding."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {}
    WIRE_DTYPES: ClassVar[dict[str, np.dtype[Any]]] = {}
    """The one dtype each array field may have; the codec rejects any other before numpy sees it."""
    schema_version: int = SCHEMA_VERSION

    def _check_version(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            raise MessageError(Reason.VERSION, f"schema_version: {self.schema_version!r}")

    def check_dims(self, obs_dim: int, act_dim: int) -> None:
        """Receiver-side checks against the receiver's own dimensions (no-op by default)."""


@dataclass(frozen=True, kw_only=True)
class TransitionBatch(TransitionColumns, Message):
    """N imagined transitions (s_i, a_i, r_i, s'_i, d_i) from one actor incarnation:
    the :class:`~scenaug.common.wire.columns.TransitionColumns` plus who sent them.

    Transition k is identified by (actor_id, incarnation, first_seq + k); the
    learner's exactly-once accounting keys on that triple. ``policy_version``
    is the version that chose ``action`` (-1: the PID guide drove), and
    ``policy_generation`` the learner generation of those weights ("" when the
    PID guide drove every step). An actor flushes its batch when the generation
    of its weights changes, so one generation per batch is exact.
    ``config_fingerprint`` is the sender's
    :func:`~scenaug.common.config.config_fingerprint`; the learner refuses
    batches from a config other than its own. ``mac`` is
    :meth:`authenticator` under the key the incarnation received at its join
    (:class:`~scenaug.common.wire.messages.JoinVerdict`): whoever reads a
    batch learns its incarnation, but cannot make another one it would accept.
    """

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "actor_id": "scalar", "incarnation": "scalar", "batch_seq": "scalar",
        "first_seq": "scalar", "policy_generation": "scalar", "config_fingerprint": "scalar", "mac": "scalar",
        **{name: "array" for name in COLUMNS},
    }  # fmt: skip
    WIRE_DTYPES: ClassVar[dict[str, np.dtype[Any]]] = {name: spec.dtype for name, spec in COLUMNS.items()}
    actor_id: str
    incarnation: str
    batch_seq: int
    first_seq: int
    config_fingerprint: str
    policy_generation: str = ""
    mac: str = ""
    """HMAC-SHA256 (hex) of everything else in the batch, keyed per incarnation ("" unsigned)."""

    def __post_init__(self) -> None:
        self._check_version()
        check_str("mac", self.mac, allow_empty=True)
        check_id("actor_id", self.actor_id)
        check_id("incarnation", self.incarnation, MAX_INCARNATION_CHARS)
        check_int("batch_seq", self.batch_seq, 0)
        check_int("first_seq", self.first_seq, 0, MAX_SEQ)
        check_str("policy_generation", self.policy_generation, allow_empty=True)
        check_str("config_fingerprint", self.config_fingerprint)
        check_array("observation", self.observation, F32, (None, None), finite=True)
        n, obs_dim = self.observation.shape
        if n == 0:
            raise MessageError(Reason.SHAPE, "observation: empty batch")
        widths: dict[str, tuple[int | None, ...]] = {"": (), "obs": (obs_dim,), "act": (None,)}
        for name, spec in COLUMNS.items():
            check_array(name, getattr(self, name), spec.dtype, (n, *widths[spec.width]), spec.finite)
        if self.step.min() < 0:
            raise MessageError(Reason.VALUE, "step: negative step index")
        if self.policy_version.min() < -1:
            raise MessageError(Reason.VALUE, "policy_version: below -1")
        if not (self.rho > 0).all():
            raise MessageError(Reason.VALUE, "rho: must be > 0")
        if (np.abs(self.action) > 1.0).any():
            # Actors clip every action to [-1, 1] (actors/rollout.py) and tanh bounds the policy's:
            # anything beyond is no action, and replay stores what passes here.
            raise MessageError(Reason.VALUE, "action: must be in [-1, 1]")
        if self.controller.min() < 0 or self.controller.max() >= len(Controller):
            raise MessageError(Reason.VALUE, f"controller: must be in [0, {len(Controller)})")
        if (self.terminal & self.truncated).any():
            raise MessageError(Reason.VALUE, "terminal/truncated: a step cannot be both")

    def check_dims(self, obs_dim: int, act_dim: int) -> None:
        if self.observation.shape[1] != obs_dim:
            raise MessageError(
                Reason.SHAPE, f"observation: shape {self.observation.shape}, expected (N, {obs_dim})"
            )
        if self.action.shape[1] != act_dim:
            raise MessageError(Reason.SHAPE, f"action: shape {self.action.shape}, expected (N, {act_dim})")

    def authenticator(self, key: bytes) -> str:
        """HMAC-SHA256 under ``key`` of every field but ``mac``: the header (sequence numbers
        included) and each column's dtype, shape and bytes, each framed by its length so that
        no two different batches hash the same bytes."""
        mac = hmac.new(key, digestmod=hashlib.sha256)
        header = (self.schema_version, self.actor_id, self.incarnation, self.batch_seq, self.first_seq,
                  self.policy_generation, self.config_fingerprint)  # fmt: skip
        for value in header:
            text = repr(value).encode()
            mac.update(len(text).to_bytes(4, "little") + text)
        for name in COLUMNS:
            arr = np.ascontiguousarray(getattr(self, name))
            shape = f"{arr.dtype.str}{arr.shape}".encode()
            mac.update(len(shape).to_bytes(4, "little") + shape + arr.nbytes.to_bytes(8, "little"))
            mac.update(arr.data)
        return mac.hexdigest()

    def verifies(self, key: bytes) -> bool:
        """Whether ``mac`` is this batch's :meth:`authenticator` under ``key`` (constant time)."""
        return hmac.compare_digest(self.mac, self.authenticator(key))

    def signed(self, key: bytes) -> TransitionBatch:
        """This batch with its ``mac`` under ``key`` (the sender's; no validation, like :meth:`trusted`)."""
        batch = object.__new__(type(self))
        for f in fields(self):
            object.__setattr__(batch, f.name, getattr(self, f.name))
        object.__setattr__(batch, "mac", self.authenticator(key))
        return batch

    @property
    def seq(self) -> IntArray:
        """Per-transition sequence numbers first_seq, first_seq + 1, ..."""
        return np.arange(self.first_seq, self.first_seq + self.count, dtype=np.int64)

    @classmethod
    def build(cls, **kwargs: Any) -> TransitionBatch:
        """Construct from array-likes, casting each array to its wire dtype, and validate."""
        for name, spec in COLUMNS.items():
            if name in kwargs:
                kwargs[name] = np.ascontiguousarray(kwargs[name], dtype=spec.dtype)
        return cls(**kwargs)

    @classmethod
    def trusted(cls, columns: TransitionColumns, **header: Any) -> TransitionBatch:
        """The sender's construction: ``columns`` (already in their wire dtypes) plus the
        header fields, without validation. The receiver's codec validates every batch
        anyway, and only its checks protect the learner; see the module docstring."""
        names = [f.name for f in fields(cls)]
        unknown = header.keys() - set(names) | header.keys() & set(COLUMNS)
        if unknown:
            raise TypeError(f"TransitionBatch.trusted: unexpected header fields {sorted(unknown)}")
        defaults = {f.name: f.default for f in fields(cls) if f.default is not MISSING}
        values = {**defaults, **header, **columns.column_dict()}
        if missing := [name for name in names if name not in values]:
            raise TypeError(f"TransitionBatch.trusted: missing header fields {missing}")
        batch = object.__new__(cls)
        for name in names:
            object.__setattr__(batch, name, values[name])
        return batch


@dataclass(frozen=True, kw_only=True)
class PolicyWeights(Message):
    """Policy tensors at ``version`` (monotone within ``learner_generation``)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "version": "scalar", "learner_generation": "scalar", "learner_session": "scalar",
        "learner_updates": "scalar", "env_steps": "scalar", "tensors": "array_dict",
    }  # fmt: skip
    WIRE_DTYPES: ClassVar[dict[str, np.dtype[Any]]] = {"tensors": F32}
    version: int
    learner_generation: str
    learner_session: str
    """The publishing learner process. After a crash, a resumed learner re-issues
    versions from its checkpoint: a new session is newer whatever its version."""
    learner_updates: int
    """Learner updates made when these weights were taken."""
    env_steps: int
    """Transitions the learner had taken in by then: the run's clock (``train.eval_interval``)."""
    tensors: dict[str, FloatArray]

    def __post_init__(self) -> None:
        self._check_version()
        check_int("version", self.version, 0)
        check_str("learner_session", self.learner_session)
        check_int("learner_updates", self.learner_updates, 0)
        check_int("env_steps", self.env_steps, 0)
        check_str("learner_generation", self.learner_generation)
        check_tensors("tensors", self.tensors, self.WIRE_DTYPES["tensors"])
        if not self.tensors:
            raise MessageError(Reason.VALUE, "tensors: no tensors")


@dataclass(frozen=True, kw_only=True)
class Control(Message):
    """The learner's fleet state, sent periodically and idempotent to apply.

    ``credit[tag] = limit``: the incarnation whose
    :func:`~scenaug.common.runs.incarnation_tag` is ``tag`` may send the
    transitions with sequence numbers below ``limit``. A position, not a count:
    it survives lost or repeated messages, and lost transitions cannot make
    the two sides disagree. Keyed by the tag, so that no incarnation (the
    secret that lets a client publish as that actor) is ever broadcast.

    ``acked[tag] = position``: the learner has that incarnation's transitions
    below ``position`` on disk (``replay.persist``; without it, in replay), so
    the actor may forget them; it keeps the rest, to resend to a restarted learner.
    """

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "learner_generation": "scalar", "learner_session": "scalar", "policy_version": "scalar",
        "warmup": "scalar", "stop": "scalar", "final": "scalar", "config_fingerprint": "scalar",
        "stage": "scalar", "credit": "credit", "acked": "credit",
    }  # fmt: skip
    learner_generation: str
    learner_session: str
    """New at every learner process start (a resumed learner keeps its generation):
    credit counts what this session received, so actors restart their count on a change."""
    policy_version: int
    """The newest published version (-1: none yet); an actor behind it asks policy/latest."""
    warmup: bool
    """True while the PID guide should drive (fleet-wide warm-up not done)."""
    stop: bool
    final: bool
    """The run is over and ``policy_version`` is its final policy: the evaluator scores it
    and exits (``stop`` comes earlier, when the actors must pause)."""
    config_fingerprint: str
    """The learner's config fingerprint: an actor on another config stops with a clear error."""
    stage: int = 0
    """Index of the run's current stage (:class:`~scenaug.common.stages.Stages`, the same
    on both sides: ``pretrain`` is fingerprinted); actors act on that stage's map."""
    credit: dict[str, int] = field(default_factory=dict)
    acked: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._check_version()
        check_str("learner_generation", self.learner_generation)
        check_str("learner_session", self.learner_session)
        check_int("policy_version", self.policy_version, -1)
        check_bool("warmup", self.warmup)
        check_bool("stop", self.stop)
        check_bool("final", self.final)
        check_str("config_fingerprint", self.config_fingerprint)
        check_int("stage", self.stage, 0, MAX_STAGE)
        for name in ("credit", "acked"):
            positions = getattr(self, name)
            if not isinstance(positions, dict):
                raise MessageError(Reason.FIELD, f"{name}: expected a dict")
            for tag, position in positions.items():
                check_str(f"{name} key", tag)
                check_int(f"{name}[{tag!r}]", position, 0, MAX_SEQ)


@dataclass(frozen=True, kw_only=True)
class Stats(Message):
    """Flat metrics of one process (``metrics`` names use slash namespaces)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"role": "scalar", "sender_id": "scalar", "metrics": "scalar"}
    role: str
    sender_id: str
    metrics: dict[str, MetricValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._check_version()
        if self.role not in ROLES:
            raise MessageError(Reason.VALUE, f"role: {self.role!r} is not one of {', '.join(ROLES)}")
        check_str("sender_id", self.sender_id)
        if not isinstance(self.metrics, dict):
            raise MessageError(Reason.FIELD, "metrics: expected a dict")
        for name, value in self.metrics.items():
            check_str("metrics key", name, max_chars=MAX_METRIC_NAME_CHARS)
            if isinstance(value, str):
                continue
            check_float(f"metrics[{name!r}]", value)


@dataclass(frozen=True, kw_only=True)
class EvalResult(Message):
    """Scores of the deterministic policy at ``policy_version`` on each evaluation task.

    ``task_names`` .. ``outcomes`` are the 8 test tasks, reported and never
    selected on; ``validation_*`` is the validation suite on the training map,
    which the learner chooses ``best.pt`` on.
    """

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "policy_version": "scalar", "learner_generation": "scalar", "learner_updates": "scalar", "env_steps": "scalar",
        "task_names": "str_tuple", "outcomes": "str_tuple",
        "scores": "array", "mean_score": "scalar", "success_rate": "array", "mean_steps": "array",
        "trajectories": "array_dict",
        "validation_names": "str_tuple", "validation_scores": "array", "validation_mean": "scalar",
    }  # fmt: skip
    WIRE_DTYPES: ClassVar[dict[str, np.dtype[Any]]] = {
        "scores": F64, "success_rate": F64, "mean_steps": F64, "trajectories": F32, "validation_scores": F64,
    }  # fmt: skip
    policy_version: int
    learner_generation: str
    learner_updates: int
    env_steps: int
    """Transitions the learner had taken in when the scored weights were published."""
    task_names: tuple[str, ...]
    scores: npt.NDArray[np.float64]
    """S per task, in task_names order."""
    mean_score: float
    success_rate: npt.NDArray[np.float64]
    mean_steps: npt.NDArray[np.float64]
    outcomes: tuple[str, ...]
    """Per task: reached, collided or timeout."""
    validation_names: tuple[str, ...]
    """The validation tasks (``val/00``, ...), in validation_scores order."""
    validation_scores: npt.NDArray[np.float64]
    validation_mean: float
    """Mean S over the validation suite: the model-selection score."""
    trajectories: dict[str, FloatArray] = field(default_factory=dict)
    """Optional monitoring data, e.g. ``"env1_0/xy"`` -> (T, 2) float32."""

    def __post_init__(self) -> None:
        self._check_version()
        check_int("policy_version", self.policy_version, -1)
        check_str("learner_generation", self.learner_generation, allow_empty=True)
        check_int("learner_updates", self.learner_updates, 0)
        check_int("env_steps", self.env_steps, 0)
        if not isinstance(self.task_names, tuple) or not self.task_names:
            raise MessageError(Reason.FIELD, "task_names: expected a non-empty tuple")
        for name in self.task_names:
            check_str("task_names item", name)
        n = len(self.task_names)
        for name in ("scores", "success_rate", "mean_steps"):
            check_array(name, getattr(self, name), self.WIRE_DTYPES[name], (n,), finite=True)
        if not isinstance(self.outcomes, tuple) or len(self.outcomes) != n:
            raise MessageError(Reason.SHAPE, f"outcomes: expected {n} entries, one per task")
        for outcome in self.outcomes:
            if outcome not in OUTCOMES:
                raise MessageError(Reason.VALUE, f"outcomes: {outcome!r} is not one of {', '.join(OUTCOMES)}")
        check_float("mean_score", self.mean_score)
        if not isinstance(self.validation_names, tuple) or not self.validation_names:
            raise MessageError(Reason.FIELD, "validation_names: expected a non-empty tuple")
        for name in self.validation_names:
            check_str("validation_names item", name)
        check_array("validation_scores", self.validation_scores, F64, (len(self.validation_names),), finite=True)
        check_float("validation_mean", self.validation_mean)
        check_tensors("trajectories", self.trajectories, self.WIRE_DTYPES["trajectories"])


# The served config (the module docstring says how a join goes).

ConfigValue = bool | int | float | str


@dataclass(frozen=True, kw_only=True)
class RunConfig(Message):
    """The run's config as the learner serves it on ``config``, and its fingerprint
    (which the receiver recomputes: a reply whose values are not its config's is refused)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"fingerprint": "scalar", "values": "scalar"}
    fingerprint: str
    values: dict[str, ConfigValue]

    def __post_init__(self) -> None:
        self._check_version()
        check_str("fingerprint", self.fingerprint)
        check_config_values("values", self.values)


@dataclass(frozen=True, kw_only=True)
class ConfigJoin(Message):
    """A join request on ``config/join/<role>/<id>`` (the key says who): the config the
    sender would run with, ``source``, its ``--config`` ("" when it took the learner's), and
    ``tag``, the incarnation tag an actor asks to be admitted with ("": the config alone)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {"source": "scalar", "values": "scalar", "tag": "scalar"}
    source: str
    values: dict[str, ConfigValue]
    tag: str = ""

    def __post_init__(self) -> None:
        self._check_version()
        check_text("source", self.source, allow_empty=True)
        check_config_values("values", self.values)
        check_str("tag", self.tag, allow_empty=True)


@dataclass(frozen=True, kw_only=True)
class JoinVerdict(Message):
    """The learner's answer to a ConfigJoin: accepted, or refused with one text per differing
    key; ``fingerprint`` is the learner's, so an answer for another config is told apart.
    An admission (a ConfigJoin with a ``tag``) carries the incarnation's ``batch_key`` (hex:
    every batch's ``mac`` is keyed by it); ``retry`` marks a refusal that may pass later
    (the actor id is alive: an old incarnation whose token the zenoh lease has not yet ended)."""

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "accepted": "scalar", "fingerprint": "scalar", "differences": "str_tuple", "batch_key": "scalar",
        "retry": "scalar",
    }  # fmt: skip
    accepted: bool
    fingerprint: str
    differences: tuple[str, ...] = ()
    batch_key: str = ""
    retry: bool = False

    def __post_init__(self) -> None:
        self._check_version()
        check_str("fingerprint", self.fingerprint)
        check_verdict(self.accepted, self.differences)
        check_str("batch_key", self.batch_key, allow_empty=True)
        check_bool("retry", self.retry)
        if self.batch_key and (not self.accepted or not all(c in "0123456789abcdef" for c in self.batch_key)):
            raise MessageError(Reason.VALUE, "batch_key: lowercase hex, and only in an acceptance")
        if self.retry and self.accepted:
            raise MessageError(Reason.VALUE, "retry: only a refusal may be retried")


__all__ = [
    "MAC_KEY_BYTES", "SCHEMA_VERSION", "ConfigJoin", "ConfigValue", "Control", "EvalResult", "JoinVerdict", "Message", "MessageError", "PolicyWeights", "Reason", "Stats",
    "RunConfig", "TransitionBatch",
]  # fmt: skip
