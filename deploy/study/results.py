"""A study's tidy results table: one row per evaluated episode.

`scenaug study` writes it and `scenaug report` reads it; the columns are
defined here once. One row per (method, seed, env_steps, suite, task) keeps
the table tidy in the Wickham sense: every grouping the report needs (per
suite, family, outcome, method, over seeds, over env steps) is a filter and
a group-by, with no reshaping::

    write_table(path, rows)                   # results.csv, or results.parquet via pyarrow
    table = read_table(path)                  # dict of numpy columns, checked
    scores = table["score"][table["suite"] == "paper8"]

CSV is the default (no dependency; a researcher opens it anywhere); a path
ending in ``.parquet`` uses pyarrow, which is then required.
"""

from __future__ import annotations

import csv
import gc
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import get_type_hints

import numpy as np

from scenaug.common.errors import ScenaugError


@dataclass(frozen=True)
class ResultRow:
    """One evaluated episode of one member of one method."""

    study: str
    method: str
    seed: int
    env_steps: int
    wall_s: float
    """Seconds the run had trained when it was evaluated (summed over its resumes); NaN where
    the run's records do not say (written before they kept it), never a made-up 0."""
    suite: str
    family: str
    """The suite's breakdown: the map for env*-50, the generator family for generated-100."""
    task: str
    score: float
    """The paper's S: 1 - 2 T / T_max on success, -1 otherwise."""
    success: bool
    outcome: str
    """A :class:`scenaug.common.wire.vocabulary.Outcome` value: reached, collided or timeout."""
    spl: float
    """Success weighted by optimal over actual path length; NaN where either is unknown
    (a record from before paths were logged), so that averages skip it rather than count 0."""
    time_s: float


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(ResultRow))
_KINDS: dict[str, type] = get_type_hints(ResultRow)


class ResultsTableError(ScenaugError):
    """A results table that is missing, unreadable or lacks a column."""


def write_table(path: Path, rows: Iterable[ResultRow]) -> Path:
    """Write every row (replacing the file, via a temporary name, so a reader never sees half a table)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    data = [astuple(r) for r in rows]
    if path.suffix == ".parquet":
        _write_parquet(tmp, data)
    else:
        with tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(COLUMNS)
            writer.writerows(data)
    tmp.replace(path)
    return path


def _write_parquet(path: Path, data: list[tuple[object, ...]]) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ResultsTableError(f"{path.name}: a .parquet table needs pyarrow (pip install pyarrow)") from exc
    columns = {name: [row[i] for row in data] for i, name in enumerate(COLUMNS)}
    pq.write_table(pa.table(columns), str(path))


def read_table(path: Path) -> dict[str, np.ndarray]:
    """The table as one numpy array per column (str columns as str, numbers as float/int/bool)."""
    path = Path(path)
    if not path.is_file():
        raise ResultsTableError(f"{path}: no results table there")
    raw: Mapping[str, Sequence[object]] = _read_parquet(path) if path.suffix == ".parquet" else _read_csv(path)
    missing = [c for c in COLUMNS if c not in raw]
    if missing:
        raise ResultsTableError(f"{path}: missing column(s) {', '.join(missing)}; expected {', '.join(COLUMNS)}")
    return {c: _typed(path, c, raw[c]) for c in COLUMNS}


def _read_csv(path: Path) -> Mapping[str, list[str]]:
    # A paper-sized study has ~0.7M rows: the cyclic garbage collector, run on every few
    # hundred new lists, would take more time than the parsing (none of these objects
    # forms a cycle), so it is off while the rows are read and split into columns.
    enabled = gc.isenabled()
    gc.disable()
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ResultsTableError(f"{path}: empty file, not a results table")
            rows = list(reader)
        bad = next((i for i, row in enumerate(rows) if len(row) != len(header)), None)
        if bad is not None:
            raise ResultsTableError(f"{path}:{bad + 2}: {len(rows[bad])} fields, the header has {len(header)}")
        return {h: [row[i] for row in rows] for i, h in enumerate(header)}
    finally:
        if enabled:
            gc.enable()


def _read_parquet(path: Path) -> Mapping[str, list[object]]:
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ResultsTableError(f"{path}: reading a .parquet table needs pyarrow (pip install pyarrow)") from exc
    return pq.read_table(str(path)).to_pydict()


def _typed(path: Path, column: str, values: Sequence[object]) -> np.ndarray:
    kind = _KINDS[column]
    try:
        if kind is bool:
            return np.array([v if isinstance(v, bool) else str(v) in ("True", "true", "1") for v in values], bool)
        if kind is int:
            return np.fromiter(map(int, values), dtype=np.int64, count=len(values))  # type: ignore[arg-type]
        if kind is float:
            return np.fromiter(map(float, values), dtype=np.float64, count=len(values))  # type: ignore[arg-type]
    except ValueError as exc:
        raise ResultsTableError(f"{path}: column {column}: {exc}") from None
    # Few distinct values (methods, suites, tasks): number them, then one numpy gather.
    index = {v: i for i, v in enumerate(dict.fromkeys(values))}
    codes = np.fromiter(map(index.__getitem__, values), dtype=np.int64, count=len(values))
    return np.array([str(v) for v in index], dtype=str)[codes]
