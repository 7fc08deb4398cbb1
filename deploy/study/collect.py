"""The rows of a study's results table (:mod:`scenaug.deploy.study.results`), collected from
what its members wrote.

Every row comes from a file a member run already keeps, so the table can be
rebuilt at any time, after any resume, and is never the only copy of a result::

    rows = study_rows(study_dir, study)          # study: the parsed study.json
    write_results(study_dir, study)              # results.csv, atomically (deploy/study/results.py)
    score_snapshots(study_dir, study, suites)    # the broad suites, once per snapshot (cached)

Per member (``runs[i]["dir"]`` of study.json):

* ``eval.jsonl``: the test suite (the record's ``suite``: ``paper8``, or ``map:<name>``
  for a run on its own map, ``eval.suite``) from ``scores``/``outcomes``/``steps`` (family =
  the task's map), suite ``validation`` from the ``validation_*`` keys (family =
  the training map, ``env.map``). SPL is 0 (no optimal length is stored with
  these records); time_s = steps × ``env.control_period_s``; wall_s = the record's
  ``wall_s`` (seconds the member had trained, :mod:`scenaug.deploy.train.evaluation`),
  NaN (unknown) for a record written before it was kept: never a made-up 0.
* ``snapshots/policy-<n>.<suite>.json``: the per-episode scores of snapshot n on a
  broad suite, written by :func:`score_snapshots` and valid while the snapshot
  file is the one it scored (its size and mtime are kept in the cache).

A resume replays from its checkpoint, so eval.jsonl can hold records of a
branch that was lost (evaluated after the last checkpoint, before the crash),
followed by the resumed run's records of the same steps. :func:`history`
keeps what the resumed run says: a record whose env_steps is not past the
previous one's rewinds the history to before it. Hence no duplicates.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from scenaug.common.config.sections import EnvConfig, ValidationConfig, load_config
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.eval_suites import PAPER8, chosen_test_suite
from scenaug.common.runs import SNAPSHOT_DIR, atomic_write_text
from scenaug.common.wire.vocabulary import Outcome
from scenaug.deploy.study.results import ResultRow, write_table


RESULTS_FILE = "results.csv"
VALIDATION = "validation"
Record = Mapping[str, Any]


def read_records(eval_log: Path) -> list[dict[str, Any]]:
    """The complete JSON lines of an eval.jsonl (a line cut by a crash is left out)."""
    try:
        lines = eval_log.read_text().splitlines()
    except OSError:
        return []
    out = []
    for line in lines:
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and "env_steps" in record:
            out.append(record)
    return out


def history(records: Iterable[Record]) -> list[Record]:
    """The member's history as its last (resumed) run sees it: a record at env_steps e
    drops every earlier record at e or later (they belong to a branch a resume replaced)."""
    kept: list[Record] = []
    for record in records:
        while kept and int(kept[-1]["env_steps"]) >= int(record["env_steps"]):
            kept.pop()
        kept.append(record)
    return kept


@dataclass(frozen=True)
class Member:
    """One (method, seed) run of the study and what its rows need from its config."""

    study: str
    method: str
    seed: int
    root: Path
    train_map: str
    control_period_s: float
    optima: Mapping[str, float]
    """Task key -> shortest-path length (m) of the paper8 and validation tasks, for SPL."""

    def spl(self, task: str, outcome: str, path_m: object) -> float:
        """SPL of one recorded episode; NaN without its path length (older records) or optimum."""
        optimum = self.optima.get(task, math.nan)
        if not isinstance(path_m, (int, float)) or not math.isfinite(optimum):
            return math.nan
        return optimum / max(float(path_m), optimum) if outcome == Outcome.REACHED.value else 0.0

    def row(self, env_steps: int, wall_s: float, suite: str, family: str, task: str, score: float,
            outcome: str, spl: float, time_s: float) -> ResultRow:  # fmt: skip
        success = outcome == Outcome.REACHED.value
        return ResultRow(self.study, self.method, self.seed, env_steps, wall_s, suite, family, task, float(score),
                         success, outcome, float(spl), float(time_s))  # fmt: skip


def members(study_dir: Path, study: Mapping[str, Any]) -> list[Member]:
    """The study's members that have started (their config.toml exists)."""
    out = []
    for run in study.get("runs", []):
        root = study_dir / str(run["dir"])
        if not (root / "config.toml").is_file():
            continue
        cfg = load_config(root / "config.toml")
        out.append(Member(str(study["name"]), str(run["method"]), int(run["seed"]), root, cfg.env.map,
                          cfg.env.control_period_s, task_optima(cfg.env, cfg.validation, cfg.eval.suite)))  # fmt: skip
    return out


def task_optima(env_cfg: EnvConfig, val_cfg: ValidationConfig, eval_suite: str = "") -> dict[str, float]:
    """Shortest-path lengths of the tasks a trainer's eval records name (its test suite and validation suite)."""
    return dict(_optima(env_cfg.map, env_cfg.robot_radius_m, val_cfg, eval_suite))


@lru_cache(maxsize=16)
def _optima(train_map: str, radius_m: float, val_cfg: ValidationConfig, eval_suite: str) -> tuple[tuple[str, float], ...]:
    from scenaug.actors.evaluation.validation import validation_tasks  # local: builds a world
    from scenaug.common.maps.planning import shortest_path_length

    tests = chosen_test_suite(train_map, eval_suite, radius_m).suite.tasks()
    tasks = [*tests, *validation_tasks(EnvConfig(map=train_map, robot_radius_m=radius_m), val_cfg)]
    out = []
    for map_name, task in tasks:
        length = shortest_path_length(load_map(map_name, radius_m), task.start_xy, task.goal_xy, radius_m)
        key = task.name if "/" in task.name else f"{map_name}/{task.name}"
        out.append((key, math.nan if length is None else length))
    return tuple(out)


def record_rows(member: Member, records: Sequence[Record]) -> list[ResultRow]:
    """paper8 and validation rows of a member's history (records without outcomes are skipped)."""
    kept = history(records)
    if not kept:
        return []
    rows: list[ResultRow] = []
    for r in kept:
        if "outcomes" not in r:
            continue
        steps, wall_s = int(r["env_steps"]), record_wall_s(r)
        for suite, prefix in ((str(r.get("suite", PAPER8)), ""), (VALIDATION, "validation_")):
            outcomes, counts = r.get(f"{prefix}outcomes", {}), r.get(f"{prefix}steps", {})
            paths = r.get(f"{prefix}path_m", {})
            for task, score in r.get(f"{prefix}scores", {}).items():
                family = member.train_map if suite == VALIDATION else task.split("/", 1)[0]
                outcome = str(outcomes[task])
                rows.append(member.row(steps, wall_s, suite, family, task, score, outcome,
                                       member.spl(task, outcome, paths.get(task)),
                                       int(counts[task]) * member.control_period_s))  # fmt: skip
    return rows


def record_wall_s(record: Record) -> float:
    """The seconds the member had trained at this evaluation; NaN where the record does not say."""
    value = record.get("wall_s")
    return float(value) if isinstance(value, (int, float)) else math.nan


def snapshot_files(root: Path) -> list[tuple[int, Path]]:
    """(env_steps, path) of a member's snapshots, in env-step order."""
    found = []
    for path in (root / SNAPSHOT_DIR).glob("policy-*.pt"):
        tail = path.stem.removeprefix("policy-")
        if tail.isdigit():
            found.append((int(tail), path))
    return sorted(found)


def cache_path(snapshot: Path, suite: str) -> Path:
    return snapshot.with_name(f"{snapshot.stem}.{suite}.json")


def _identity(snapshot: Path) -> list[int]:
    st = snapshot.stat()
    return [st.st_size, st.st_mtime_ns]


def read_cache(snapshot: Path, suite: str) -> dict[str, Any] | None:
    """The cached scores of ``snapshot`` on ``suite``, or None (missing, stale or unreadable)."""
    try:
        data = json.loads(cache_path(snapshot, suite).read_text())
        return data if data.get("snapshot") == _identity(snapshot) else None
    except (OSError, ValueError, AttributeError):
        return None


def snapshot_rows(member: Member, walls: Mapping[int, float], suites: Sequence[str]) -> list[ResultRow]:
    """The broad-suite rows of a member's snapshots that are scored already. ``walls``: env_steps ->
    wall_s of the member's records; a snapshot is kept at a record, so it has that record's wall_s
    (NaN where there is none)."""
    rows = []
    for env_steps, snapshot in snapshot_files(member.root):
        for suite in suites:
            data = read_cache(snapshot, suite)
            if data is None:
                continue
            wall_s = walls.get(env_steps, math.nan)
            for e in data["episodes"]:
                rows.append(member.row(env_steps, wall_s, suite, e["family"], e["task"], e["score"], e["outcome"],
                                       e["spl"], e["time_s"]))  # fmt: skip
    return rows


def study_rows(study_dir: Path, study: Mapping[str, Any]) -> list[ResultRow]:
    suites = [str(s) for s in study.get("suites", [])]
    rows: list[ResultRow] = []
    for member in members(study_dir, study):
        records = read_records(member.root / "eval.jsonl")
        rows += record_rows(member, records)
        kept = history(records)
        if kept and suites:
            rows += snapshot_rows(member, {int(r["env_steps"]): record_wall_s(r) for r in kept}, suites)
    return rows


def write_results(study_dir: Path, study: Mapping[str, Any]) -> int:
    """Rewrite ``results.csv`` from the members' files; the number of rows."""
    rows = study_rows(study_dir, study)
    write_table(study_dir / RESULTS_FILE, rows)
    return len(rows)


# ---- broad suites on the snapshots -----------------------------------------
def score_snapshots(study_dir: Path, study: Mapping[str, Any], stop: threading.Event | None = None) -> int:
    """Score every member's snapshots on the study's suites where no valid cache is; the
    number of (snapshot, suite) pairs scored; stops between pairs when ``stop`` is set."""
    suites = [str(s) for s in study.get("suites", [])]
    if not suites:
        return 0
    done = 0
    for member in members(study_dir, study):
        for _, snapshot in snapshot_files(member.root):
            for suite in suites:
                if (stop is not None and stop.is_set()) or read_cache(snapshot, suite) is not None:
                    continue
                write_cache(snapshot, suite, score_on_suite(snapshot, suite))
                done += 1
    return done


def write_cache(snapshot: Path, suite: str, scored: Mapping[str, Any]) -> None:
    data = {"snapshot": _identity(snapshot), **scored}
    atomic_write_text(cache_path(snapshot, suite), json.dumps(data) + "\n")


def score_on_suite(snapshot: Path, suite_name: str) -> dict[str, Any]:
    """One snapshot on one suite, batched over its episodes: its wall time and per-episode rows."""
    import torch

    from scenaug.actors.evaluation.suite_episodes import evaluate_suite
    from scenaug.common.maps.eval_suites import load_suite
    from scenaug.deploy.evaluate import load_policy
    from scenaug.common.checkpoint import load_checkpoint

    agent, cfg, _ = load_policy(snapshot)
    suite = load_suite(suite_name, robot_radius_m=cfg.env.robot_radius_m)
    with torch.no_grad():
        report = evaluate_suite(lambda obs: agent.act(obs, deterministic=True), cfg.env, suite)
    families = {ep.task.name: ep.family for ep in suite.episodes}
    episodes = [
        {"task": r.key, "family": families.get(r.task_name, r.map_name), "score": float(r.score),
         "outcome": str(r.outcome), "spl": float(r.spl), "time_s": float(r.time_s)}
        for r in report.results
    ]  # fmt: skip
    wall_time = load_checkpoint(snapshot).get("wall_time", snapshot.stat().st_mtime)
    return {"wall_time": float(wall_time), "episodes": episodes}
