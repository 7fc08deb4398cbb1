"""Eval suites: every shipped pair is clear and solvable, stored lengths match the planner, bad files fail clearly."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from scenaug.common.errors import MapError
from scenaug.common.maps.catalog import eval_tasks, load_map
from scenaug.common.maps.spec import Task, placement_problem
from scenaug.common.maps.planning import line_of_sight, shortest_path_length
from scenaug.common.maps.suite_pairs import near_pair
from scenaug.common.maps.eval_suites import load_suite, suite_names, write_suite

SHIPPED = ("paper8", "env1-50", "env2-50", "env3-50", "env4-50", "validation")
MARGIN_M = 0.1


@pytest.mark.slow
def test_the_shipped_suites_are_listed() -> None:
    assert set(SHIPPED) <= set(suite_names())
    for name in SHIPPED:
        assert load_suite(name).name == name


@pytest.mark.slow
@pytest.mark.parametrize("name", suite_names())  # the generator's suites too, once they ship
def test_every_stored_pair_is_clear_solvable_and_its_length_recomputes(name: str) -> None:
    suite = load_suite(name)
    clear = 0.2 + (MARGIN_M if name.endswith("-50") else 0.0)
    for ep in suite.episodes:
        spec = load_map(ep.map_name)
        for xy in (ep.task.start_xy, ep.task.goal_xy):
            assert placement_problem(spec, xy, clear) == "", (ep.task.name, xy)
        length = shortest_path_length(spec, ep.task.start_xy, ep.task.goal_xy, 0.2)
        assert length is not None, ep.task.name
        assert ep.optimal_length_m == pytest.approx(length, abs=1e-5), ep.task.name


@pytest.mark.slow
@pytest.mark.parametrize("map_name", ["env1", "env2", "env3", "env4"])
def test_fifty_pairs_per_map_mostly_blocked_and_spread_over_the_map(map_name: str) -> None:
    suite = load_suite(f"{map_name}-50")
    spec = load_map(map_name)
    assert len(suite.episodes) == 50 and {ep.map_name for ep in suite.episodes} == {map_name}
    blocked = [not line_of_sight(spec, ep.task.start_xy, ep.task.goal_xy) for ep in suite.episodes]
    assert sum(blocked) >= 40  # the straight line crosses an obstacle in at least 80% of the pairs
    assert all(ep.optimal_length_m > math.dist(ep.task.start_xy, ep.task.goal_xy) for ep, b in zip(suite.episodes, blocked) if b)
    dists = sorted(math.dist(ep.task.start_xy, ep.task.goal_xy) for ep in suite.episodes)
    diagonal = math.hypot(*spec.size)
    assert dists[0] < 2.0 and dists[-1] > 0.6 * diagonal  # short and far goals
    assert max(b - a for a, b in zip(dists, dists[1:])) < 0.1 * diagonal  # no hole in between
    paper = [t for m, t in eval_tasks() if m == map_name]
    assert not any(near_pair(ep.task, t, 0.5) for ep in suite.episodes for t in paper)


def test_paper8_is_the_eight_tasks() -> None:
    suite = load_suite("paper8")
    assert [(ep.map_name, ep.task) for ep in suite.episodes] == [
        (m, Task(t.name, t.start_xy, pytest.approx(t.start_yaw, abs=1e-12), t.goal_xy)) for m, t in eval_tasks()  # type: ignore[arg-type]
    ]
    assert suite.families() == ["env1", "env2", "env3", "env4"]


def _episode(**task: Any) -> dict[str, Any]:
    body = {"name": "t/00", "start": [1.0, 1.0], "yaw_deg": 0.0, "goal": [3.0, 1.0], **task}
    return {"map": "env3", "family": "env3", "task": body, "optimal_length_m": 5.0}


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(episode=[]), r"top level: unknown key 'episode'; did you mean 'episodes'\?"),
        (lambda d: d["episodes"][0].update(map="env9"), r"episodes\[0\]\.map: unknown map 'env9'"),
        (lambda d: d["episodes"][0].update(map="generated/nope.json"), r"episodes\[0\]\.map: map file generated/nope.json: no such file"),
        (lambda d: d["episodes"][0]["task"].update(yaw=3), r"episodes\[0\]\.task: unknown key 'yaw'; did you mean 'yaw_deg'\?"),
        (lambda d: d["episodes"][0]["task"].update(start=[1.0, 0.1]), r"episodes\[0\]\.task\.start: on map env3: \(1\.0, 0\.1\) is 0\.100 m from"),
        (lambda d: d["episodes"][0].update(optimal_length_m=1.5), r"episodes\[0\]\.optimal_length_m: 1\.5 m is shorter than the straight"),
        (lambda d: d["episodes"].append(d["episodes"][0]), r"episodes\[1\]\.task\.name: 't/00' repeats an earlier task's name"),
        (lambda d: d.update(episodes=[]), r"episodes: expected a non-empty list"),
    ],
)
def test_a_bad_suite_file_is_one_line_naming_the_problem(tmp_path: Path, edit: Any, message: str) -> None:
    data: dict[str, Any] = {"name": "mine", "description": "", "seed": 0, "episodes": [_episode()]}
    load_suite(_write(tmp_path, data))  # the unedited file is good
    edit(data)
    with pytest.raises(MapError, match=message) as err:
        load_suite(_write(tmp_path, data))
    assert "\n" not in str(err.value) and str(err.value).startswith(f"suite file {tmp_path / 'mine.json'}: ")


def test_unknown_suite_name_lists_the_known_ones() -> None:
    with pytest.raises(MapError, match=r"unknown suite 'env9-50'; known suites: .*env1-50"):
        load_suite("env9-50")


def test_write_suite_on_a_user_map_next_to_the_suite_file(tmp_path: Path) -> None:
    # The hook the map generator uses: (map ref, family, tasks) groups in, lengths computed.
    room = {"name": "room", "bounds": [0, 0, 6, 4], "obstacles": [{"type": "rect", "center": [3, 2], "size": [1, 3]}]}
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "room.json").write_text(json.dumps(room))
    tasks = [Task("room-2/00", (1.0, 2.0), 0.0, (5.0, 2.0)), Task("room-2/01", (1.0, 0.5), 1.0, (1.0, 3.5))]
    suite = write_suite(tmp_path / "room-2.json", "room-2", "two pairs", 3, [("maps/room.json", "rooms", tasks)])
    assert suite.seed == 3 and [ep.family for ep in suite.episodes] == ["rooms", "rooms"]
    assert Path(suite.episodes[0].map_name) == (tmp_path / "maps" / "room.json").resolve()
    blocked, free = suite.episodes[0].optimal_length_m, suite.episodes[1].optimal_length_m
    assert blocked > 4.0 + 0.5 and free == pytest.approx(3.0, abs=1e-9)  # around the wall; straight
    assert load_suite(tmp_path / "room-2.json") == suite
    with pytest.raises(MapError, match=r"task room-2/02: goal \(5\.0, 2\.0\) unreachable"):
        walled = {**room, "obstacles": [{"type": "rect", "center": [3, 2], "size": [1, 4]}]}
        (tmp_path / "maps" / "room.json").write_text(json.dumps(walled))
        write_suite(tmp_path / "x.json", "x", "", 0, [("maps/room.json", "rooms", [Task("room-2/02", (1.0, 2.0), 0.0, (5.0, 2.0))])])
