"""Typed, validated config sections from TOML and ``--set`` text: the machinery under config.py.

A section is a frozen dataclass whose annotations are the whole schema:
``bool``, ``int``, ``float``, ``str`` and ``Literal[...]`` fields and nested
sections. Values are checked against the annotation (no silent casts), and a
``Literal`` field's allowed values are written only in its annotation:
:func:`check_choices` enforces them on every construction, from a file, an
override or code.

    build_dataclass(Config, {"env": {"reward": "dense"}}, "")
    path, value = parse_override("env.map=env2"); merge_override(data, path, value)
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, fields
from typing import Any, Literal

import tomllib
from scenaug.common.errors import ConfigError

_UNSET = object()


def check(cond: bool, key: str, msg: str, value: object = _UNSET) -> None:
    if not cond:
        got = "" if value is _UNSET else f", got {value!r}"
        raise ConfigError(f"{key}: {msg}{got}")


def check_positive(section: object, prefix: str, *names: str) -> None:
    """:func:`check` that each named field is > 0, in the order named: ``<prefix><name>: must be > 0, got …``."""
    for name in names:
        check(getattr(section, name) > 0, prefix + name, "must be > 0", getattr(section, name))


def check_non_negative(section: object, prefix: str, *names: str) -> None:
    """:func:`check` that each named field is >= 0, in the order named."""
    for name in names:
        check(getattr(section, name) >= 0, prefix + name, "must be >= 0", getattr(section, name))


_CHOICES: dict[type[Any], dict[str, tuple[Any, ...]]] = {}


def _choices(cls: type[Any]) -> dict[str, tuple[Any, ...]]:
    """The allowed values of each ``Literal`` field of a section (read from its annotations once)."""
    if cls not in _CHOICES:
        hints = typing.get_type_hints(cls)
        _CHOICES[cls] = {n: typing.get_args(h) for n, h in hints.items() if typing.get_origin(h) is Literal}
    return _CHOICES[cls]


def check_choices(section: object, prefix: str) -> None:
    """Raise ConfigError when a ``Literal`` field holds a value its annotation does not list."""
    cls: type[Any] = type(section)
    for name, allowed in _choices(cls).items():
        value = getattr(section, name)
        if value not in allowed:
            raise ConfigError(f"{prefix}{name}: {value!r} is not one of {', '.join(map(repr, allowed))}")


def coerce(key: str, value: Any, annotation: Any) -> Any:
    """Check a TOML/CLI value against a field annotation (no silent casts)."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed:
            raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported field type {annotation!r}")  # pragma: no cover


def build_dataclass(cls: type, data: dict[str, Any], prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if key not in known:
            raise ConfigError(f"{dotted}: unknown key; known keys: {', '.join(known)}")
        hint = hints[key]
        if isinstance(value, Override):
            quoted = isinstance(value.parsed, str)
            value = value.parsed if quoted or hint is not str else value.raw
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ConfigError(f"{dotted}: expected a table")
            kwargs[key] = build_dataclass(hint, value, dotted + ".")
        else:
            kwargs[key] = coerce(dotted, value, hint)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # pragma: no cover - dataclass signature mismatch
        raise ConfigError(f"{prefix or 'config'}: {exc}") from exc


@dataclass(frozen=True)
class Override:
    """A --set value: parsed as TOML, but kept as typed text for string fields,
    so ``train.run_id=123`` and ``env.map=env2`` both mean the obvious strings."""

    parsed: Any
    raw: str


def parse_override(text: str) -> tuple[list[str], Override]:
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    dotted, raw = text.split("=", 1)
    path = dotted.strip().split(".")
    if not all(path):
        raise ConfigError(f"--set {text!r}: empty key")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word is a string: env.map=env2
    return path, Override(value, raw)


def merge_override(data: dict[str, Any], path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(path)}: {part} is not a section")
        node = child
    node[path[-1]] = value


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"train": {"steps": 3}}`` -> ``{"train.steps": 3}`` (the ``--set`` spelling)."""
    out: dict[str, Any] = {}
    for name, value in data.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


def unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`flatten`: ``{"train.steps": 3}`` -> ``{"train": {"steps": 3}}``."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = out
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
    return out
