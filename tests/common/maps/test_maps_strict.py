"""Map files are as strict as configs: unknown keys, tasks outside the map, and no
stray run folder when a run names a bad map (the real `scenaug train` / `learner`)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from scenaug.common.errors import MapError
from scenaug.common.maps.catalog import load_map

WALLS = [
    {"type": "rect", "center": [1.0, 4.0], "size": [0.5, 0.5]},
    {"type": "circle", "center": [4.0, 1.0], "radius": 0.3},
    {"type": "polygon", "points": [[2.0, 4.0], [2.5, 4.0], [2.2, 4.5]]},
    {"type": "rect", "center": [2.5, 2.5], "size": [2.0, 0.2], "angle_deg": 60},
]
GOOD = {"name": "mine", "bounds": [0, 0, 5, 5], "obstacles": WALLS,
        "tasks": [{"name": "t", "start": [0.5, 0.5], "yaw_deg": 0, "goal": [4.5, 4.5]}]}  # fmt: skip


def write(tmp_path: Path, data: object, name: str = "bad.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def with_obstacle(index: int, **changes: object) -> dict:
    obstacles = [dict(o) for o in WALLS]
    obstacles[index].update(changes)
    return {**GOOD, "obstacles": obstacles}


def renamed(item: dict, old: str, new: str) -> dict:
    return {new if k == old else k: v for k, v in item.items()}


def test_the_good_file_loads_and_rotates_the_wall(tmp_path: Path) -> None:
    spec = load_map(write(tmp_path, GOOD, "good.json"))
    xs = sorted(x for x, _ in spec.obstacles[3])
    assert xs[-1] - xs[0] > 1.0  # 60 degrees: far wider than the 0.2 m of an unrotated wall


@pytest.mark.parametrize(
    ("data", "where", "key", "suggestion"),
    [
        ({**GOOD, "obstacles": [*WALLS[:3], renamed(WALLS[3], "angle_deg", "angle")]},
         r"obstacles\[3\]", "angle", "angle_deg"),
        (with_obstacle(1, radious=0.3), r"obstacles\[1\]", "radious", "radius"),
        ({**GOOD, "obstacles": [renamed(WALLS[2], "points", "point")]}, r"obstacles\[0\]", "point", "points"),
        ({**GOOD, "obstacles": [renamed(WALLS[0], "type", "typ")]}, r"obstacles\[0\]", "typ", "type"),
        ({**GOOD, "tasks": [renamed(GOOD["tasks"][0], "yaw_deg", "yaw")]}, r"tasks\[0\]", "yaw", "yaw_deg"),
        (renamed(GOOD, "obstacles", "obstacle"), "top level", "obstacle", "obstacles"),
    ],
)  # fmt: skip
def test_unknown_keys_name_file_object_key_and_close_match(
    tmp_path: Path, data: dict, where: str, key: str, suggestion: str
) -> None:
    path = write(tmp_path, data)
    with pytest.raises(MapError) as err:
        load_map(path)
    text = str(err.value)
    pattern = rf"^map file {path}: {where}: unknown key '{key}'; did you mean '{suggestion}'\? \(known keys: "
    assert re.match(pattern, text), text
    assert "\n" not in text


def test_an_unknown_key_without_a_close_match_lists_the_known_keys(tmp_path: Path) -> None:
    with pytest.raises(MapError, match=r"obstacles\[0\]: unknown key 'colour' \(known keys: type, center, size, angle_deg\)$"):
        load_map(write(tmp_path, with_obstacle(0, colour="red")))


@pytest.mark.parametrize(
    ("task", "field", "problem"),
    [
        ({"start": [0.5, 0.5], "goal": [17, 4]}, "goal", r"is outside the map \(bounds \[0, 0, 5, 5\]\)"),
        ({"start": [-1, 2], "goal": [4.5, 4.5]}, "start", "is outside the map"),
        ({"start": [1.0, 4.0], "goal": [4.5, 4.5]}, "start", r"is inside obstacles\[0\]$"),
        ({"start": [0.5, 0.5], "goal": [4.0, 1.05]}, "goal", r"is inside obstacles\[1\]$"),
    ],
)  # fmt: skip
def test_tasks_outside_the_map_or_in_an_obstacle_say_so(
    tmp_path: Path, task: dict, field: str, problem: str
) -> None:
    with pytest.raises(MapError, match=rf"tasks\[0\]\.{field}: \(.*\) {problem}") as err:
        load_map(write(tmp_path, {**GOOD, "tasks": [task]}))
    assert " m from an obstacle" not in str(err.value)


def scenaug(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    """The real console script, as a user runs it (its own process, its own stderr)."""
    env = {**os.environ, "SCENAUG_LOG": "WARNING"}
    cmd = [sys.executable, "-m", "scenaug.deploy.cli", *argv, "--run-dir", str(tmp_path / "runs"), "--rerun", "off"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("role", "data", "setting", "expected"),
    [
        ("train", {**GOOD, "obstacles": [renamed(WALLS[3], "angle_deg", "angle")]}, "env.map",
         "obstacles[0]: unknown key 'angle'; did you mean 'angle_deg'?"),
        ("train", {**GOOD, "tasks": [{"start": [0.5, 0.5], "goal": [17, 4]}]}, "pretrain.map",
         "tasks[0].goal: (17.0, 4.0) is outside the map"),
        ("learner", {**GOOD, "bounds": [0, 0, 5]}, "env.map", "bounds: expected [xmin, ymin, xmax, ymax]"),
    ],
)  # fmt: skip
def test_a_bad_map_is_one_line_and_leaves_no_run_folder(
    tmp_path: Path, role: str, data: dict, setting: str, expected: str
) -> None:
    path = write(tmp_path, data)
    staged = ["--set", "pretrain.steps=10"] if setting.startswith("pretrain.") else []
    done = scenaug(tmp_path, role, "--set", f"{setting}={path}", *staged, "--run-id", "x")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"scenaug {role}: error: map file {path}: {expected}"), lines
    assert not (tmp_path / "runs").exists()
