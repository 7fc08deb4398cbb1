"""What a study runs, and what is left of it: pure planning, packing and resume decisions.

A study is methods × seeds at one budget. Its plan is written once, as
``studies/<name>/study.json``, before anything runs; the same command later
compares its plan with that file and goes on only if they agree::

    plan = StudyPlan.make(name, preset, steps, seeds, methods)   # methods: {name: MethodSpec}
    groups = pack(plan, stackable={"sac_sr": True, "ddpg_sg": False}, pack_size=None)
    write_study(out, plan, groups, extra)           # or check_same_plan(read_study(out), plan)
    for g in groups:
        action = decide(group_facts(out / g.dir, g), plan.steps)   # DONE, RESUME or START

Packing: the seeds of one delayed-SAC method go into ``scenaug train --seeds K``
processes of ``pack_size`` seeds each (all of them by default); a method the
stacked trainer refuses (:func:`scenaug.deploy.train.members.check_stackable`) gets
one serial process per seed. A group of one seed is a single run (``--seeds 1``
writes the single-run layout), so its member directory is the group directory.

Resume, per group (all members of a group step together): DONE when every
member has an evaluation at ``steps`` or later and its ``summary.json``;
RESUME when the group has a ``checkpoint.pt``; else START (a group that never
checkpointed starts over, its partial directory cleared first).
"""

from __future__ import annotations

import enum
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenaug.common.errors import ConfigError
from scenaug.common.runs import atomic_write_text

STUDY_FILE = "study.json"
RUNS_DIR = "runs"
SUMMARY_FILE = "summary.json"  # the name learner/selection.py writes (not imported: this module stays light)


@dataclass(frozen=True)
class MethodSpec:
    """One method of a study: a config (preset or TOML path) and its ``--set`` overrides."""

    config: str
    overrides: tuple[str, ...] = ()

    def as_json(self) -> dict[str, Any]:
        return {"config": self.config, "set": list(self.overrides)}


@dataclass(frozen=True)
class StudyPlan:
    """Methods × seeds at ``steps`` env steps per run (what study.json records)."""

    name: str
    preset: str | None
    steps: int
    seeds: tuple[int, ...]
    methods: Mapping[str, MethodSpec]

    @classmethod
    def make(
        cls, name: str, preset: str | None, steps: int, seeds: Sequence[int], methods: Mapping[str, MethodSpec]
    ) -> StudyPlan:
        """The plan, checked: ConfigError (one line) on an empty or malformed one."""
        if steps <= 0:
            raise ConfigError(f"--steps {steps}: must be > 0")
        if not seeds:
            raise ConfigError("--seeds: a study needs at least one seed")
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"seeds {list(seeds)}: repeated seed")
        if not methods:
            raise ConfigError("no methods: give --methods a,b,... or --preset NAME")
        for method in methods:
            if not method or any(c in method for c in "/\\ ,"):
                raise ConfigError(f"method name {method!r}: must be non-empty, without '/', ',' or spaces")
        return cls(name, preset, steps, tuple(seeds), dict(methods))

    def as_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "preset": self.preset, "steps": self.steps, "seeds": list(self.seeds),
            "methods": {m: spec.as_json() for m, spec in self.methods.items()},
        }  # fmt: skip


@dataclass(frozen=True)
class RunGroup:
    """One training process: ``method`` at ``seeds``, in ``dir`` (relative to the study directory)."""

    method: str
    seeds: tuple[int, ...]
    stacked: bool
    """Run as ``scenaug train --seeds K`` (K > 1); else a single run (``--seed S``)."""

    @property
    def name(self) -> str:
        """Also the run id: ``sac_sr-s0`` (one seed) or ``sac_sr-s0-4`` (seeds 0…4, packed)."""
        if len(self.seeds) == 1:
            return f"{self.method}-s{self.seeds[0]}"
        return f"{self.method}-s{self.seeds[0]}-{self.seeds[-1]}"

    @property
    def dir(self) -> str:
        return f"{RUNS_DIR}/{self.name}"

    def member_dir(self, seed: int) -> str:
        """The member's run directory: the group's own for a single run, ``seed-<s>/`` inside a packed one."""
        return f"{self.dir}/seed-{seed}" if self.stacked else self.dir


def pack(plan: StudyPlan, stackable: Mapping[str, bool], pack_size: int | None = None) -> list[RunGroup]:
    """The processes of ``plan``: per stackable method, consecutive seeds in groups of
    ``pack_size`` (default: all); per other method, one group per seed.

    >>> plan = StudyPlan.make("s", None, 1000, [0, 1, 2], {"sac_sr": MethodSpec("sac_sr")})
    >>> [g.name for g in pack(plan, {"sac_sr": True}, pack_size=2)]
    ['sac_sr-s0-1', 'sac_sr-s2']
    """
    if pack_size is not None and pack_size < 1:
        raise ConfigError(f"--pack {pack_size}: must be >= 1")
    seeds = list(plan.seeds)
    size = pack_size or len(seeds)
    groups: list[RunGroup] = []
    for method in plan.methods:
        if not stackable[method]:
            groups += [RunGroup(method, (s,), stacked=False) for s in seeds]
            continue
        for i in range(0, len(seeds), size):
            chunk = tuple(seeds[i : i + size])
            groups.append(RunGroup(method, chunk, stacked=len(chunk) > 1))
    return groups


def runs_json(groups: Sequence[RunGroup]) -> list[dict[str, Any]]:
    """study.json's ``runs``: one entry per (method, seed) with its member run directory."""
    return [{"method": g.method, "seed": s, "dir": g.member_dir(s)} for g in groups for s in g.seeds]


# ---- study.json ------------------------------------------------------------
def read_study(out: Path) -> dict[str, Any] | None:
    """The study.json at ``out``, or None when there is none; ConfigError if unreadable."""
    path = out / STUDY_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a study file ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a study file (expected a JSON object)")
    return data


def plan_differences(saved: Mapping[str, Any], plan: StudyPlan) -> list[str]:
    """What differs between a saved study.json and ``plan`` (methods, their configs and
    overrides, seeds, steps), in words; empty when they agree."""
    new = plan.as_json()
    diffs = [f"{key} {saved.get(key)!r} -> {new[key]!r}" for key in ("steps", "seeds") if saved.get(key) != new[key]]
    old_methods = saved.get("methods") or {}
    if list(old_methods) != list(new["methods"]):
        diffs.append(f"methods {','.join(old_methods)} -> {','.join(new['methods'])}")
    for method in set(old_methods) & set(new["methods"]):
        if old_methods[method] != new["methods"][method]:
            diffs.append(f"{method} {json.dumps(old_methods[method])} -> {json.dumps(new['methods'][method])}")
    return diffs


def check_same_plan(out: Path, saved: Mapping[str, Any], plan: StudyPlan) -> None:
    """ConfigError (one line) when ``out`` holds a study with another plan."""
    diffs = plan_differences(saved, plan)
    if diffs:
        raise ConfigError(
            f"{out} holds a study with a different plan ({'; '.join(diffs[:3])}); "
            "use another --out, or --force to replace its plan"
        )


def write_study(out: Path, plan: StudyPlan, groups: Sequence[RunGroup], extra: Mapping[str, Any]) -> None:
    """study.json: the plan, the member run directories, and ``extra`` (suites, intervals)."""
    data = {**plan.as_json(), **extra, "runs": runs_json(groups)}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / STUDY_FILE, json.dumps(data, indent=1) + "\n")


# ---- resume decisions -------------------------------------------------------
class Action(enum.StrEnum):
    DONE = "done"
    RESUME = "resume"
    START = "start"


@dataclass(frozen=True)
class MemberFacts:
    last_eval_steps: int | None
    """env_steps of the member's last eval.jsonl record (None: no record)."""
    summary: bool
    """Whether its summary.json exists (written at the end of the run)."""


@dataclass(frozen=True)
class GroupFacts:
    checkpoint: bool
    members: tuple[MemberFacts, ...]


def decide(facts: GroupFacts, steps: int) -> Action:
    """DONE, RESUME or START for one group (see the module docstring).

    >>> done = MemberFacts(last_eval_steps=3000, summary=True)
    >>> decide(GroupFacts(True, (done, done)), 3000), decide(GroupFacts(True, (done, MemberFacts(2000, False))), 3000)
    (<Action.DONE: 'done'>, <Action.RESUME: 'resume'>)
    """
    finished = all(m.summary and m.last_eval_steps is not None and m.last_eval_steps >= steps for m in facts.members)
    if facts.members and finished:
        return Action.DONE
    return Action.RESUME if facts.checkpoint else Action.START


def last_eval_steps(eval_log: Path) -> int | None:
    """env_steps of the last complete line of an eval.jsonl (None when it has none)."""
    try:
        lines = eval_log.read_text().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            return int(json.loads(line)["env_steps"])
        except (ValueError, KeyError, TypeError):
            continue  # a line cut by a crash
    return None


def group_facts(study_dir: Path, group: RunGroup) -> GroupFacts:
    """What is on disk for ``group`` under ``study_dir``."""
    members = []
    for seed in group.seeds:
        root = study_dir / group.member_dir(seed)
        members.append(MemberFacts(last_eval_steps(root / "eval.jsonl"), (root / SUMMARY_FILE).is_file()))
    return GroupFacts((study_dir / group.dir / "checkpoint.pt").is_file(), tuple(members))
