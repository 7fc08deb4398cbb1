"""The config written back out as TOML, with every key's docstring as a comment.

:func:`load_config` reads TOML with the stdlib ``tomllib``, which has no
writer. The config holds only ``str``, ``int``, ``float``, ``bool`` and nested
sections (see :mod:`scenaug.common.config.typed`), so a small emitter for those
types covers it exactly, and unlike a general TOML writer it can put each
field's docstring above the key. Two uses:

* ``runs/<run>/config.toml``, the full resolved config of a run, loadable with ``--config``;
* ``scenaug config show [PRESET]``, every key with its value and docstring.

    >>> from scenaug.common.config.sections import load_config
    >>> cfg = load_config("sac_saug")
    >>> import tomllib
    >>> load_config(tomllib.loads(config_toml(cfg))) == cfg
    True
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
import re
import textwrap
import typing
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

from scenaug.common.config.sections import Config, to_dict
from scenaug.common.errors import RunDirError
from scenaug.common.runs import atomic_write_text, describe_os_error

CONFIG_FILE = "config.toml"
"""The run's resolved config, in ``runs/<run>/``."""
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")

Docs = Mapping[str, str]
"""Docstring by dotted key (``"env.map"``); a section's own docstring under its name (``"env"``)."""


def toml_value(value: object) -> str:
    """One TOML value; ``bool`` before ``int``, since ``True`` is an ``int`` in Python.

    >>> [toml_value(v) for v in (True, 3, 1e-4, float("inf"), 'a "b"\\n')]
    ['true', '3', '0.0001', 'inf', '"a \\\\"b\\\\"\\\\n"']
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest text that reads back as the same float; always has '.' or 'e'
    if isinstance(value, str):
        # JSON's escapes are all valid TOML escapes; TOML also forbids a raw DEL.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    raise TypeError(f"no TOML form for {type(value).__name__} {value!r}")


def toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else toml_value(key)


def dumps_toml(data: Mapping[str, Any], docs: Docs | None = None, _prefix: str = "") -> str:
    """``data`` (nested dicts of str, int, float, bool) as TOML: a table's plain keys,
    then one ``[section]`` per nested dict. ``docs`` become ``#`` comments."""
    docs = docs or {}
    lines: list[str] = []
    tables = {k: v for k, v in data.items() if isinstance(v, Mapping)}
    for key, value in data.items():
        if key not in tables:
            lines += _comment(docs.get(_prefix + key))
            lines.append(f"{toml_key(key)} = {toml_value(value)}")
    for key, table in tables.items():
        dotted = _prefix + key
        header = ".".join(toml_key(part) for part in dotted.split("."))
        lines += ["", *_comment(docs.get(dotted)), f"[{header}]"]
        body = dumps_toml(table, docs, dotted + ".")
        if body:
            lines.append(body)
    return "\n".join(lines).lstrip("\n")


def _comment(doc: str | None) -> list[str]:
    return [f"# {line}".rstrip() for line in doc.splitlines()] if doc else []


def config_toml(cfg: Config, docs: Docs | None = None) -> str:
    """The whole config as TOML that :func:`load_config` reads back to an equal Config."""
    return dumps_toml(to_dict(cfg), docs) + "\n"


def write_config_toml(cfg: Config, run_root: Path) -> Path:
    """``runs/<run>/config.toml`` (atomic): what ``--config runs/<run>/config.toml`` reruns."""
    path = run_root / CONFIG_FILE
    header = f"# The resolved config of run {run_root.name}; rerun it with --config {path}\n"
    try:
        atomic_write_text(path, header + config_toml(cfg))
    except OSError as exc:  # at start, so one error line rather than a run without its record
        raise RunDirError(f"{path}: cannot write the run's config: {describe_os_error(exc)}") from exc
    return path


# ---- docstrings -----------------------------------------------------------------------------------
def field_docs(cls: type) -> dict[str, str]:
    """The string literal after each field of a dataclass (CleanRL's ``Args`` style), by field name.

    Read from the source with ``ast``: Python keeps no trace of these literals at run time.

    >>> from scenaug.common.config.sections import AugmentConfig
    >>> field_docs(AugmentConfig)["max_scale"]
    'M in Eq. 12: rho ~ U[1, M] for an augmented episode.'
    """
    body = _class_node(cls).body
    docs: dict[str, str] = {}
    for node, after in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):  # fmt: skip
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def _class_node(cls: type) -> ast.ClassDef:
    node = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    assert isinstance(node, ast.ClassDef), f"{cls.__name__}: source is not a class"
    return node


@cache
def config_docs(cls: type = Config, prefix: str = "") -> Docs:
    """Every documented key of ``cls`` and its sections, by dotted key (see :data:`Docs`)."""
    docs: dict[str, str] = {prefix + k: v for k, v in field_docs(cls).items()}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        section = hints[f.name]
        if isinstance(section, type) and dataclasses.is_dataclass(section):
            own = ast.get_docstring(_class_node(section))  # not dataclass's generated "EnvConfig(map: ...)"
            if own:
                docs[prefix + f.name] = own
            docs.update(config_docs(section, f"{prefix}{f.name}."))
    return docs


def shown_docs(cls: type = Config) -> dict[str, str]:
    """:func:`config_docs`, plus the allowed values of each ``Literal`` key (what `config show` prints).

    >>> shown_docs()["env.reward"].splitlines()[-1]
    "one of: 'sparse', 'dense'"
    """
    docs = dict(config_docs(cls))
    for key, allowed in _literal_keys(cls).items():
        choices = "one of: " + ", ".join(map(repr, allowed))
        docs[key] = f"{docs[key]}\n{choices}" if key in docs else choices
    return docs


def _literal_keys(cls: type, prefix: str = "") -> dict[str, tuple[object, ...]]:
    out: dict[str, tuple[object, ...]] = {}
    for name, hint in typing.get_type_hints(cls).items():
        if typing.get_origin(hint) is typing.Literal:
            out[prefix + name] = typing.get_args(hint)
        elif isinstance(hint, type) and dataclasses.is_dataclass(hint):
            out |= _literal_keys(hint, f"{prefix}{name}.")
    return out
