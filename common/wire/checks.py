"""Field checks of the wire messages, and the error they raise with its reason.

One module so that each rule (an id's length, a sequence number's range, an
array's exact dtype and shape) is written once and names the field it failed on;
:mod:`scenaug.common.wire.messages` applies them in each message's constructor.

    >>> try:
    ...     check_int("first_seq", -1, 0)
    ... except MessageError as err:
    ...     print(err.reason.value, "|", err)
    value | first_seq: -1 is below 0
"""

from __future__ import annotations

import hashlib
import math
import re
from enum import Enum
from typing import Any

import numpy as np

from scenaug.common.errors import SchemaError
from scenaug.common.wire.columns import BOOL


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
    :class:`~scenaug.common.config.Config` is for the receiver to say (the wire knows no config)."""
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
