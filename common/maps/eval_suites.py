"""Evaluation suites: named, seeded, fixed sets of (map, start, goal) stored as data files.

Eight tasks are eight episodes: one lucky turn moves their mean by 0.25. A
suite is a larger fixed set, stored as JSON in ``common/maps/suites/<name>.json``
so that every run, study and report scores the same episodes, and each
episode carries the length of its shortest feasible path (the SPL
denominator, :func:`scenaug.common.maps.planning.shortest_path_length`)::

    suite_names()                      # ['env1-50', ..., 'paper8', 'validation', ...]
    suite = load_suite("env2-50")      # or a path to a user's suite file
    for ep in suite.episodes:          # SuiteEpisode(map_name, family, task, optimal_length_m)
        load_map(ep.map_name)          # a built-in name or an absolute path: load_map takes both
    suite.tasks()                      # [(map_name, Task), ...], the form evaluate() takes
    chosen_test_suite("lab.yaml").suite   # what a run on that map is tested on: its own tasks (eval.suite)

File format (lengths in metres, yaw in degrees)::

    {"name": "env2-50", "description": "...", "seed": 0,
     "episodes": [{"map": "env2", "family": "env2",
                   "task": {"name": "env2-50/07", "start": [x, y], "yaw_deg": d, "goal": [x, y]},
                   "optimal_length_m": 7.31}]}

``"map"`` is a built-in map name, or a path to a map file relative to
``common/maps/`` (``"generated/maze-003.json"``), else relative to the suite
file's folder, else absolute. Loading checks the keys (an unknown key is an
error naming the closest known one), that each map loads, that every start
and goal is clear of obstacles by more than the robot radius, that task
names are unique and optimal lengths positive and at least the straight-line
distance. Solvability and the stored lengths are checked against the
planner by the tests (``tests/common/maps/test_suites.py``), not at every load.

:func:`write_suite` is the one builder every suite goes through, shipped
ones (:mod:`scenaug.actors.map_tools.suite_build`) and generated ones alike: it takes
(map, family, tasks) groups, computes each optimal length and writes the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from scenaug.common.errors import MapError
from scenaug.common.maps.catalog import BUILTIN_MAPS, load_map
from scenaug.common.maps.spec import (
    ROBOT_RADIUS_M, MapSpec, Task, json_number, json_object, json_xy, placement_problem, read_json_file,
)  # fmt: skip
from scenaug.common.maps.planning import optimal_length

_TOP_KEYS = ("name", "description", "seed", "episodes")
_EPISODE_KEYS = ("map", "family", "task", "optimal_length_m")
_TASK_KEYS = ("name", "start", "yaw_deg", "goal")
LENGTH_SLACK_M = 1e-5
"""An optimal length may not be shorter than the straight start-goal distance by more than this
(lengths are stored rounded to 10 µm)."""


@dataclass(frozen=True)
class SuiteEpisode:
    """One fixed episode: where, which family of worlds it stands for, the task, and the
    length of the shortest feasible path from start to goal."""

    map_name: str
    """A built-in map name or an absolute path to a map file: what ``load_map`` takes."""
    family: str
    task: Task
    optimal_length_m: float


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    episodes: tuple[SuiteEpisode, ...]
    seed: int = 0

    def tasks(self) -> list[tuple[str, Task]]:
        """(map, task) pairs in suite order, as :func:`scenaug.actors.evaluation.paper_tasks.evaluate` takes them."""
        return [(ep.map_name, ep.task) for ep in self.episodes]

    def families(self) -> list[str]:
        """The families in order of first appearance."""
        return list(dict.fromkeys(ep.family for ep in self.episodes))


def suites_dir() -> Path:
    """The folder of the shipped suite files."""
    return Path(str(resources.files("scenaug.common.maps") / "suites"))


def maps_dir() -> Path:
    return Path(str(resources.files("scenaug.common") / "maps"))


def suite_names() -> list[str]:
    """Names of the shipped suites, sorted (a user's suite file is loaded by path)."""
    return sorted(p.stem for p in suites_dir().glob("*.json"))


def load_suite(name_or_path: str | Path, robot_radius_m: float = ROBOT_RADIUS_M) -> Suite:
    """Load a shipped suite by name or a suite file by path; a bad file is one MapError line."""
    text = str(name_or_path)
    looks_like_path = text.endswith(".json") or "/" in text or "\\" in text
    path = Path(text) if looks_like_path else suites_dir() / f"{text}.json"
    if not path.is_file():
        if looks_like_path:
            raise MapError(f"suite file {text}: no such file")
        raise MapError(f"unknown suite {text!r}; known suites: {', '.join(suite_names())} (or a path to a .json file)")
    return parse_suite(read_json_file(path, "suite file"), str(path), path.parent, robot_radius_m)


def resolve_map(ref: str, base_dir: Path | None = None) -> str:
    """What ``load_map`` takes for a suite's ``"map"``: a built-in name as is, a file path
    resolved against ``common/maps/``, then ``base_dir``; raises MapError if none exists."""
    if ref in BUILTIN_MAPS or not (ref.endswith((".json", ".yaml", ".yml")) or "/" in ref or "\\" in ref):
        return ref
    for folder in (maps_dir(), base_dir):
        if folder is not None and (folder / ref).is_file():
            return str((folder / ref).resolve())
    if Path(ref).is_absolute() and Path(ref).is_file():
        return ref
    raise MapError(f"map file {ref}: no such file (looked in {maps_dir()}" + (f" and {base_dir})" if base_dir else ")"))


def _fail(src: str, where: str, msg: str) -> MapError:
    return MapError(f"suite file {src}: {where}: {msg}")


def _text(src: str, where: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise _fail(src, where, f"expected a non-empty string, got {value!r}")
    return value


def _task(src: str, where: str, item: Any, spec: MapSpec, radius_m: float) -> Task:
    raw = json_object(src, where, item, _TASK_KEYS, _fail)
    start = json_xy(src, f"{where}.start", raw.get("start"), _fail)
    goal = json_xy(src, f"{where}.goal", raw.get("goal"), _fail)
    for label, xy in (("start", start), ("goal", goal)):
        problem = placement_problem(spec, xy, radius_m)
        if problem:
            raise _fail(src, f"{where}.{label}", f"on map {spec.name}: {problem}")
    yaw = math.radians(json_number(src, f"{where}.yaw_deg", raw.get("yaw_deg", 0.0), _fail))
    return Task(_text(src, f"{where}.name", raw.get("name")), start, math.atan2(math.sin(yaw), math.cos(yaw)), goal)


def parse_suite(data: Any, src: str, base_dir: Path | None = None, robot_radius_m: float = ROBOT_RADIUS_M) -> Suite:
    """Validate a decoded suite file; ``src`` names it in errors, ``base_dir`` resolves its map paths."""
    top = json_object(src, "top level", data, _TOP_KEYS, _fail)
    name = _text(src, "name", top.get("name"))
    seed = top.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(src, "seed", f"expected an integer >= 0, got {seed!r}")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise _fail(src, "description", "expected a string")
    raw = top.get("episodes")
    if not isinstance(raw, list) or not raw:
        raise _fail(src, "episodes", "expected a non-empty list")
    specs: dict[str, MapSpec] = {}
    episodes: list[SuiteEpisode] = []
    for i, item in enumerate(raw):
        where = f"episodes[{i}]"
        ep = json_object(src, where, item, _EPISODE_KEYS, _fail)
        ref = _text(src, f"{where}.map", ep.get("map"))
        try:
            map_name = resolve_map(ref, base_dir)
            spec = specs[map_name] if map_name in specs else load_map(map_name, robot_radius_m)
        except MapError as exc:
            raise _fail(src, f"{where}.map", str(exc)) from None
        specs[map_name] = spec
        task = _task(src, f"{where}.task", ep.get("task"), spec, robot_radius_m)
        length = json_number(src, f"{where}.optimal_length_m", ep.get("optimal_length_m"), _fail)
        if length < math.dist(task.start_xy, task.goal_xy) - LENGTH_SLACK_M:
            raise _fail(src, f"{where}.optimal_length_m", f"{length} m is shorter than the straight start-goal distance")
        family = _text(src, f"{where}.family", ep.get("family", spec.name))
        episodes.append(SuiteEpisode(map_name, family, task, length))
    seen: set[str] = set()
    for i, e in enumerate(episodes):
        if e.task.name in seen:
            raise _fail(src, f"episodes[{i}].task.name", f"{e.task.name!r} repeats an earlier task's name")
        seen.add(e.task.name)
    return Suite(name, description, tuple(episodes), seed)


# ---------------------------------------------------------------- building


def write_suite(
    path: Path,
    name: str,
    description: str,
    seed: int,
    groups: Sequence[tuple[str, str, Sequence[Task]]],
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> Suite:
    """Write suite ``name`` to ``path``: for each (map ref, family, tasks) group, every task
    with its optimal length from the planner. Returns the suite as :func:`load_suite` reads it.

    ``map ref`` is what the file stores (a built-in name or a path relative to
    ``common/maps/``); task names are stored as given. The bytes depend only on the
    arguments, so a seeded builder rewrites identical files."""
    episodes: list[dict[str, Any]] = []
    for ref, family, tasks in groups:
        spec = load_map(resolve_map(ref, path.parent), robot_radius_m)
        for task in tasks:
            episodes.append({
                "map": ref,
                "family": family,
                "task": {
                    "name": task.name,
                    "start": list(task.start_xy),
                    "yaw_deg": round(math.degrees(task.start_yaw), 9),
                    "goal": list(task.goal_xy),
                },
                "optimal_length_m": round(optimal_length(spec, task, robot_radius_m), 5),
            })
    head = json.dumps({"name": name, "description": description, "seed": seed})[:-1]
    lines = ",\n".join("  " + json.dumps(e) for e in episodes)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'{head}, "episodes": [\n{lines}\n]}}\n')
    return load_suite(path, robot_radius_m)


def map_suite(ref: str, robot_radius_m: float = ROBOT_RADIUS_M) -> Suite:
    """A map's own tasks as an ad-hoc suite (``scenaug eval --map``), named ``map:<name>``.

    ``ref`` is what ``load_map`` takes (a name, a map .json, a ROS map .yaml); a file path is
    stored absolute. Each task keeps its stored optimal length (imported maps store one, for the
    default robot), else, or for another robot radius, the planner's (:func:`optimal_length`)."""
    spec = load_map(ref, robot_radius_m)
    if not spec.tasks:
        raise MapError(f"map {ref}: holds no tasks to evaluate on")
    map_name = ref if ref in BUILTIN_MAPS or not Path(ref).is_file() else str(Path(ref).resolve())
    def length(task: Task) -> float:
        stored = task.optimal_length_m
        return stored if stored is not None and robot_radius_m == ROBOT_RADIUS_M else optimal_length(spec, task, robot_radius_m)

    episodes = tuple(SuiteEpisode(map_name, spec.name, task, length(task)) for task in spec.tasks)
    return Suite(f"map:{spec.name}", f"the {len(episodes)} tasks stored in map {spec.name}", episodes)


PAPER8 = "paper8"
"""The paper's 8 test tasks, 2 on each of Env1-Env4: what a run on a built-in map is scored on."""


class ChosenSuite(NamedTuple):
    """The tasks a run's evaluations score as its test tasks, and the line that says why, when
    it is not what a reader of the paper would assume (the 8 tasks on Env1-Env4)."""

    suite: Suite
    note: str | None


def chosen_test_suite(train_map: str, suite: str = "", robot_radius_m: float = ROBOT_RADIUS_M) -> ChosenSuite:
    """The test suite of a run trained on ``train_map`` (``env.map``), given ``eval.suite``.

    ``suite`` set: that suite (a shipped name or a suite file). Empty, it follows the training
    map: ``paper8`` on a built-in map (env1 ... env4); on any other map (a user's .json, an
    imported ROS map) the tasks stored in it, as ``scenaug eval --map`` scores them
    (:func:`map_suite`, suite ``map:<name>``): a policy trained on a lab's map is tested
    there, not on Env1-Env4. A map that stores no tasks falls back to ``paper8``, said in the note."""
    if suite:
        return ChosenSuite(load_suite(suite, robot_radius_m), None)
    if train_map in BUILTIN_MAPS:
        return ChosenSuite(load_suite(PAPER8, robot_radius_m), None)
    spec = load_map(train_map, robot_radius_m)
    if not spec.tasks:
        note = (f"test tasks: {PAPER8} (the 8 tasks on Env1-Env4): the training map {spec.name} stores no tasks;"
                " set eval.suite to score another suite")  # fmt: skip
        return ChosenSuite(load_suite(PAPER8, robot_radius_m), note)
    own = map_suite(train_map, robot_radius_m)
    note = (f"test tasks: {own.name}, the {len(own.episodes)} tasks stored in the training map (not {PAPER8}"
            f" on Env1-Env4; --set eval.suite={PAPER8} scores those)")  # fmt: skip
    return ChosenSuite(own, note)
