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

import hashlib
import hmac
import math
import re
from dataclasses import MISSING, dataclass, field, fields
from enum import Enum
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import SchemaError
from scenaug.common.wire.columns import BOOL, COLUMNS, F32, FloatArray, IntArray, TransitionColumns
from scenaug.common.wire.vocabulary import OUTCOMES, ROLES, Controller

# ---------------------------------------------------------------- field rules
# Each rule (an id's length, a sequence number's range, an array's exact dtype and shape) is
# written once and names the field it failed on; every message's constructor applies them.

class Reason(str, Enum):
    """Why a payload was rejected (the RejectionCounter's second key)."""

    GARBAGE = "garbage"
    TRUNCATED = "truncated"
    OVERSIZED = "oversized"
    VERSION = "version"
    TYPE = "type"
    FIELD = "field"
    SHAPE = "shape"
    DTYPE = "dtype"
    NONFINITE = "nonfinite"
    VALUE = "value"
    STRUCTURE = "structure"
    """More values or deeper nesting than any message holds (rejected before it is built)."""
    INTERNAL = "internal"
    """A decoder or validator raised something unexpected: counted, and a gap to fix."""
    SEQUENCE = "sequence"
    """Sequence numbers beyond the credit the learner granted that identity."""
    DUPLICATE = "duplicate"
    """Sequence numbers the learner already received from that identity (a resend)."""
    SENDER = "sender"
    """A batch naming another actor than the key it was published on."""
    CONFIG = "config"
    """Sent by a process whose config fingerprint differs from the receiver's."""
    IDENTITY = "identity"
    """A batch of an incarnation that has not joined the run, or whose liveliness token is gone."""
    FORGED = "forged"
    """A batch whose ``mac`` does not verify with the key its incarnation received at its join."""


class MessageError(SchemaError):
    """A message that fails validation; ``reason`` is machine-readable, the text names the field."""

    def __init__(self, reason: Reason, message: str):
        super().__init__(message)
        self.reason = reason


MAX_ID_CHARS = 128
"""The longest id (run id, actor id, a liveliness tag): one key chunk. Every id that enters,
on the command line, in a join or in a message, is held to it (:func:`id_problem`)."""
MAX_ID_BYTES = 200
"""And its UTF-8 bytes: ids name files (``rerun/actor-<id>.rrd.N``, ``runs/<run id>/``),
which must stay under the file systems' 255-byte name limit."""
MAX_INCARNATION_CHARS = 64
"""The longest incarnation a TransitionBatch may carry (:func:`~scenaug.common.runs.new_incarnation`
makes about 25 characters: a pid and 16 hex digits)."""
MAX_METRIC_NAME_CHARS = 256
"""The longest metrics key a Stats message may carry. A key built from an identity,
``learner/accepted/<actor id>:<incarnation>``, fits at the longest ids that enter
(17 + 128 + 1 + 64 = 210); :func:`metric_name` shortens any other (an identity a
learner of an older version wrote to its state) so that none is ever invalid."""
_ID_FORBIDDEN = frozenset("*$/#?")


def id_problem(value: object, max_chars: int = MAX_ID_CHARS) -> str | None:
    """What is wrong with ``value`` as an id (a single zenoh key chunk), or None.

    The one rule for every identifier, wherever it enters (:func:`check_id` on the wire,
    :func:`~scenaug.common.wire.topics.validate_id` for keys and flags): so that no id
    names a wildcard or another key level, breaks a log line, or makes a file name or a
    derived metrics key too long.

        >>> id_problem("lab:0") is None, id_problem("a/b")
        (True, "contains '/'; ids may not contain * $ / # ? or whitespace")
    """
    if not isinstance(value, str) or not value:
        return "must be a non-empty string"
    if len(value) > max_chars:
        return f"longer than {max_chars} characters ({len(value)})"
    if len(value.encode("utf-8", "surrogatepass")) > MAX_ID_BYTES:
        return f"longer than {MAX_ID_BYTES} bytes in UTF-8"
    for ch in value:
        if ch in _ID_FORBIDDEN or ch.isspace() or not ch.isprintable():
            return f"contains {ch!r}; ids may not contain * $ / # ? or whitespace"
    if value.startswith("@"):
        return "may not start with '@' (zenoh reserves it)"
    return None


def check_id(name: str, value: Any, max_chars: int = MAX_ID_CHARS) -> None:
    """Raise MessageError (reason ``field`` or ``value``) unless ``value`` is a valid id (:func:`id_problem`)."""
    if not isinstance(value, str):
        raise MessageError(Reason.FIELD, f"{name}: expected a string, got {type(value).__name__}")
    problem = id_problem(value, max_chars)
    if problem is not None:
        raise MessageError(Reason.VALUE, f"{name} {value[:20]!r}: {problem}")


def metric_name(name: str) -> str:
    """``name`` if a Stats message may carry it, else a stable short form of it: its head
    and a digest of the whole, ``MAX_METRIC_NAME_CHARS`` long. For keys built from received
    or stored text (an identity), so that no such text can make the stats invalid.

        >>> metric_name("learner/accepted/a0:1f-00aa")
        'learner/accepted/a0:1f-00aa'
        >>> short = metric_name("learner/accepted/" + "x" * 300)
        >>> len(short), short[-17:-16], short == metric_name("learner/accepted/" + "x" * 300)
        (256, '~', True)
    """
    if 0 < len(name) <= MAX_METRIC_NAME_CHARS:
        return name
    digest = hashlib.blake2b(name.encode("utf-8", "surrogatepass"), digest_size=8).hexdigest()
    return f"{name[: MAX_METRIC_NAME_CHARS - len(digest) - 1]}~{digest}"


def check_array(
    name: str, arr: Any, dtype: np.dtype[Any], shape: tuple[int | None, ...], finite: bool = False
) -> None:
    """Raise MessageError unless ``arr`` has exactly this dtype and shape (None: any size)."""
    if not isinstance(arr, np.ndarray):
        raise MessageError(Reason.FIELD, f"{name}: expected a numpy array, got {type(arr).__name__}")
    if arr.dtype != dtype:
        raise MessageError(Reason.DTYPE, f"{name}: dtype {arr.dtype.str}, expected {dtype.str}")
    if arr.ndim != len(shape) or any(w is not None and w != d for w, d in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")"
        raise MessageError(Reason.SHAPE, f"{name}: shape {arr.shape}, expected {want}")
    if finite and not np.isfinite(arr).all():
        raise MessageError(Reason.NONFINITE, f"{name}: contains NaN or infinity")
    if dtype == BOOL and arr.size and arr.view(np.uint8).max() > 1:
        raise MessageError(Reason.VALUE, f"{name}: bool bytes must be 0 or 1")


MAX_SEQ = 2**62
"""Sequence numbers and credit limits stay far below int64 overflow."""


def check_int(name: str, value: Any, minimum: int, maximum: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise MessageError(Reason.FIELD, f"{name}: expected an int, got {type(value).__name__}")
    if value < minimum:
        raise MessageError(Reason.VALUE, f"{name}: {value} is below {minimum}")
    if maximum is not None and value > maximum:
        raise MessageError(Reason.VALUE, f"{name}: {value} is above {maximum}")


def check_str(name: str, value: Any, allow_empty: bool = False, max_chars: int = MAX_ID_CHARS) -> None:
    if not isinstance(value, str):
        raise MessageError(Reason.FIELD, f"{name}: expected a string, got {type(value).__name__}")
    if (not value and not allow_empty) or len(value) > max_chars:
        raise MessageError(Reason.VALUE, f"{name}: must be 1..{max_chars} characters")


def check_bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise MessageError(Reason.FIELD, f"{name}: expected a bool, got {type(value).__name__}")


def check_float(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(Reason.FIELD, f"{name}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise MessageError(Reason.NONFINITE, f"{name}: {value} is not finite")


MAX_TEXT_CHARS = 1024
"""A config value or a verdict's line (a map path, a key with both values) fits in this."""
MAX_CONFIG_KEYS = 512
"""More keys than any config has (about 120): a bigger map is no config."""
_CONFIG_KEY = re.compile(r"[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)?")


def check_text(name: str, value: Any, allow_empty: bool = False) -> None:
    """A printable string of at most :data:`MAX_TEXT_CHARS` (it may reach a log line or stderr)."""
    if not isinstance(value, str):
        raise MessageError(Reason.FIELD, f"{name}: expected a string, got {type(value).__name__}")
    if (not value and not allow_empty) or len(value) > MAX_TEXT_CHARS or not value.isprintable():
        raise MessageError(Reason.VALUE, f"{name}: must be {int(not allow_empty)}..{MAX_TEXT_CHARS} printable characters")


MAX_DIFFERENCES = 64
"""Differing keys a JoinVerdict may name."""


def check_verdict(accepted: Any, differences: Any) -> None:
    """A JoinVerdict's outcome: a refusal names 1..:data:`MAX_DIFFERENCES` keys (texts), an acceptance none."""
    check_bool("accepted", accepted)
    if not isinstance(differences, tuple) or len(differences) > MAX_DIFFERENCES:
        raise MessageError(Reason.FIELD, f"differences: expected a tuple of at most {MAX_DIFFERENCES} texts")
    for text in differences:
        check_text("differences item", text)
    if accepted == bool(differences):
        raise MessageError(Reason.VALUE, "differences: a refusal names its keys, an acceptance none")


def check_config_values(name: str, values: Any) -> None:
    """A flat config in ``--set`` spelling: ``{"env.reward": "sparse", ...}``, each value a
    bool, an int, a finite float or a string. Whether the keys and values make a valid
    :class:`~scenaug.common.config.sections.Config` is for the receiver to say (the wire knows no config)."""
    if not isinstance(values, dict) or not values:
        raise MessageError(Reason.FIELD, f"{name}: expected a non-empty map of config keys")
    if len(values) > MAX_CONFIG_KEYS:
        raise MessageError(Reason.VALUE, f"{name}: {len(values)} keys, more than {MAX_CONFIG_KEYS}")
    for key, value in values.items():
        check_str(f"{name} key", key)
        if not _CONFIG_KEY.fullmatch(key):
            raise MessageError(Reason.VALUE, f"{name} key {key[:40]!r}: not a section.key name")
        if isinstance(value, str):
            check_text(f"{name}[{key!r}]", value, allow_empty=True)
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int):
            check_int(f"{name}[{key!r}]", value, -MAX_SEQ, MAX_SEQ)
        else:
            check_float(f"{name}[{key!r}]", value)


def check_tensors(name: str, tensors: Any, dtype: np.dtype[Any]) -> None:
    if not isinstance(tensors, dict):
        raise MessageError(Reason.FIELD, f"{name}: expected a dict of arrays")
    for key, arr in tensors.items():
        check_str(f"{name} key", key)
        ndim = arr.ndim if isinstance(arr, np.ndarray) else 0
        check_array(f"{name}[{key!r}]", arr, dtype, (None,) * ndim, finite=True)


# ---------------------------------------------------------------- messages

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
    :func:`~scenaug.common.runs.config_fingerprint`; the learner refuses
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

    ``taken[tag] = position`` (``runtime.lockstep`` only; empty otherwise): the learner has
    taken in that incarnation's transitions below ``position`` and run the updates they made
    due; ``policy_version`` of the same message is the version the actor acts on next.
    """

    WIRE_KINDS: ClassVar[dict[str, str]] = {
        "learner_generation": "scalar", "learner_session": "scalar", "policy_version": "scalar",
        "warmup": "scalar", "stop": "scalar", "final": "scalar", "config_fingerprint": "scalar",
        "stage": "scalar", "credit": "credit", "acked": "credit", "taken": "credit",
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
    taken: dict[str, int] = field(default_factory=dict)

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
        for name in ("credit", "acked", "taken"):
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
