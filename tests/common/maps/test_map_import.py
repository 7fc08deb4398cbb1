"""A ROS map as a scenaug map: tasks, errors, the walls key and the env.map cache."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from scenaug.common.errors import MapError
from scenaug.common.maps.ros_import import ImportOptions, TASK_MARGIN_M, cache_dir, import_map, write_map
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec, parse_map
from scenaug.common.maps.planning import line_of_sight, shortest_path_length
from scenaug.common.maps.reachability import solvable
from scenaug.common.maps.eval_suites import map_suite
from tests.ros_maps import MAP_SAVER_KEYS, write_ros_map

OFFICE = Path(__file__).resolve().parents[1] / "data" / "office.yaml"


def room_pixels(h: int = 60, w: int = 80) -> np.ndarray:
    """A 4 x 3 m room at 5 cm: outer walls, an inner wall with a 1 m gap (values as map_saver writes)."""
    px = np.full((h, w), 254, dtype=np.uint8)
    px[:2, :] = px[-2:, :] = px[:, :2] = px[:, -2:] = 0
    px[20:, 38:41] = 0  # an inner wall from the bottom up to 1 m below the top
    return px


def write_room(folder: Path, pixels: np.ndarray, resolution: Any = 0.05) -> Path:
    return write_ros_map(folder, pixels, "room", ".pgm", resolution=resolution, origin=[1.0, -2.0, 0.0], **MAP_SAVER_KEYS)


@pytest.fixture(scope="module")
def office() -> tuple[dict[str, Any], MapSpec]:
    data = import_map(OFFICE, ImportOptions(min_blob_cells=4, pairs=20, seed=0))
    return data, parse_map(data, str(OFFICE))


@pytest.mark.slow
def test_office_tasks_are_clear_solvable_and_their_stored_lengths_recompute(office: tuple[dict[str, Any], MapSpec]) -> None:
    data, spec = office
    assert len(spec.tasks) == 20 and len({t.name for t in spec.tasks}) == 20
    blocked = 0
    for task in spec.tasks:
        gaps = spec.clearance(np.array([task.start_xy, task.goal_xy]))
        assert gaps.min() > ROBOT_RADIUS_M + TASK_MARGIN_M  # clear of the full-size robot and the margin
        assert solvable(spec, task.start_xy, task.goal_xy, ROBOT_RADIUS_M)  # the flood fill agrees
        again = shortest_path_length(spec, task.start_xy, task.goal_xy, ROBOT_RADIUS_M)
        assert again is not None and task.optimal_length_m is not None
        assert abs(task.optimal_length_m - again) <= 5e-6  # stored rounded to 10 um
        assert task.optimal_length_m >= math.dist(task.start_xy, task.goal_xy) - 1e-5
        blocked += not line_of_sight(spec, task.start_xy, task.goal_xy)
    assert blocked >= 16  # the suites' generator: at least 80% go round something
    assert data["bounds"] == pytest.approx([-9.4, -9.4, 9.45, 9.45])  # the free part's box, in the image's frame


def test_tasks_are_seeded(tmp_path: Path) -> None:
    path = write_room(tmp_path, room_pixels())
    first, again = import_map(path, ImportOptions(pairs=4, seed=3)), import_map(path, ImportOptions(pairs=4, seed=3))
    other = import_map(path, ImportOptions(pairs=4, seed=4))
    assert first == again and first["tasks"] != other["tasks"]
    assert first["obstacles"] == other["obstacles"]


def test_the_written_file_loads_with_its_walls_and_stored_lengths(tmp_path: Path) -> None:
    path = write_room(tmp_path, room_pixels())
    data = import_map(path, ImportOptions(pairs=3))
    spec = load_map(write_map(data, tmp_path / "out" / "room.json"))
    assert spec.name == "room" and spec.bounds == pytest.approx((1.1, -1.9, 4.9, 0.9))  # cropped to the free cells
    assert len(spec.walls) == len(data["walls"]) > 0
    assert [t.optimal_length_m for t in spec.tasks] == [t["optimal_length_m"] for t in data["tasks"]]
    seg_a, _ = spec.segments()
    assert len(seg_a) == 4 + len(spec.walls)  # the bounds, then the union's boundary (no rectangle edges)
    assert spec.scaled(2.0).walls[0] == tuple(2 * v for v in spec.walls[0])


def one_line_error(path: Path, options: ImportOptions = ImportOptions(pairs=2)) -> str:
    with pytest.raises(MapError) as err:
        import_map(path, options)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    return text


def test_an_all_occupied_map_is_one_clear_error(tmp_path: Path) -> None:
    px = np.full((10, 10), 205, dtype=np.uint8)  # all unknown, which counts as occupied
    px[0, 0] = 0
    text = one_line_error(write_room(tmp_path, px))
    assert "every cell is occupied (unknown cells count as occupied: try --unknown free)" in text


def test_a_map_with_no_room_for_the_robot_is_one_clear_error(tmp_path: Path) -> None:
    px = np.zeros((40, 40), dtype=np.uint8)
    px[5:15, 5:15] = 254  # a 0.5 m room: the 0.2 m robot + 0.1 m margin cannot stand anywhere
    px[25:35, 5:35] = 254  # a 0.5 m wide corridor: neither
    text = one_line_error(write_room(tmp_path, px))
    assert "no free region is large enough for the robot (radius 0.2 m + 0.1 m margin)" in text


@pytest.mark.parametrize(("resolution", "message"), [(0, "resolution: must be in (0, inf], got 0"), ("'5cm'", "expected a number, got '5cm'")])
def test_a_wrong_resolution_is_one_clear_error(tmp_path: Path, resolution: Any, message: str) -> None:
    assert message in one_line_error(write_room(tmp_path, room_pixels(), resolution=resolution))


def test_a_missing_image_or_yaml_is_one_clear_error(tmp_path: Path) -> None:
    path = write_room(tmp_path, room_pixels())
    (tmp_path / "room.pgm").unlink()
    assert "room.pgm: no such file" in one_line_error(path)
    with pytest.raises(MapError, match=r"room\.pgm: no such file"):
        load_map(str(path))  # env.map=room.yaml: the cache key needs the image too
    with pytest.raises(MapError, match=r"map yaml .*nothere\.yaml: no such file"):
        load_map(str(tmp_path / "nothere.yaml"))


@pytest.mark.parametrize(
    ("walls", "message"),
    [("nope", ": expected a list"), ([[0, 0, 1]], r"\[0\]: expected \[x0, y0, x1, y1\]"), ([[1, 1, 1, 1]], r"\[0\]: the segment has zero length")],
)
def test_a_bad_walls_key_is_one_line_naming_the_entry(walls: Any, message: str) -> None:
    data = {"name": "w", "bounds": [0, 0, 4, 4], "obstacles": [], "walls": walls}
    with pytest.raises(MapError, match=f"^map file w.json: walls{message}"):
        parse_map(data, "w.json")


@pytest.mark.parametrize("bad", [{"inflate_m": -0.1}, {"min_blob_cells": -1}, {"pairs": 1.5}, {"unknown": "maybe"}])
def test_bad_import_options_are_refused(bad: dict[str, Any]) -> None:
    with pytest.raises(MapError, match="map import: "):
        ImportOptions(**bad)


# ---------------------------------------------------------------- the cache


def test_env_map_yaml_converts_once_into_the_cache_and_again_when_the_image_changes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SCENAUG_CACHE", str(tmp_path / "cache"))
    path = write_room(tmp_path / "maps", room_pixels())
    spec = load_map(str(path))
    files = list((tmp_path / "cache").iterdir())
    assert len(files) == 1 and re.fullmatch(r"room-[0-9a-f]{12}\.json", files[0].name)
    assert spec == load_map(files[0]) and len(spec.tasks) == ImportOptions().pairs
    # A second load reads the cached file and does not convert: an edit to it shows.
    edited = json.loads(files[0].read_text())
    edited["description"] = "read from the cache"
    files[0].write_text(json.dumps(edited))
    assert load_map(str(path)).description == "read from the cache"
    px = room_pixels()
    px[40:45, 10:15] = 0  # a new obstacle: new bytes, new key, a second conversion
    Image.fromarray(px).save(path.parent / "room.pgm")
    changed = load_map(str(path))
    assert len(list((tmp_path / "cache").iterdir())) == 2
    assert len(changed.obstacles) > len(spec.obstacles) and changed.description != "read from the cache"


def test_the_cache_folder_follows_xdg_when_scenaug_cache_is_unset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SCENAUG_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "scenaug" / "maps"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "scenaug" / "maps"


def test_a_maps_tasks_form_an_ad_hoc_suite_with_their_lengths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SCENAUG_CACHE", str(tmp_path / "cache"))
    path = write_room(tmp_path, room_pixels())
    suite = map_suite(str(path))
    spec = load_map(str(path))
    assert suite.name == "map:room" and [ep.task for ep in suite.episodes] == list(spec.tasks)
    assert all(ep.optimal_length_m == ep.task.optimal_length_m for ep in suite.episodes)
    smaller = map_suite(str(path), 0.15)  # another robot: the stored lengths (for 0.2 m) do not hold
    for ep in smaller.episodes:
        assert ep.optimal_length_m == shortest_path_length(spec, ep.task.start_xy, ep.task.goal_xy, 0.15)
    assert any(a.optimal_length_m != b.optimal_length_m for a, b in zip(suite.episodes, smaller.episodes))
    builtin = map_suite("env2")  # no stored lengths: the planner's
    task = builtin.episodes[0].task
    assert builtin.episodes[0].optimal_length_m == shortest_path_length(load_map("env2"), task.start_xy, task.goal_xy, 0.2)
