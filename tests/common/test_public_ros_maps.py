"""The canonical public ROS maps (nav2's and TurtleBot3's, vendored in ``data/nav2`` and
``data/turtlebot3`` with their Apache-2.0 notices) import fast and small, as map_server reads
them, once per fleet, and train by default.

Time and memory are measured in a fresh interpreter (``VmHWM`` of ``/proc/self/status``: ``ru_maxrss`` would report the pytest worker's own peak, which Linux carries across exec), with
generous bounds: CI is a busy 2-core box. Tests that start processes are in the slow tier.
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from scenaug.common.config.sections import EnvConfig
from scenaug.common.errors import MapError
from scenaug.common.maps.ros_import import TASK_MARGIN_M, ImportOptions, cache_dir, import_map
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import ROBOT_RADIUS_M, parse_map
from scenaug.common.config.method import ValidationConfig
from scenaug.common.maps.occupancy import read_map_yaml
from tests.ros_maps import MAP_SAVER_KEYS, write_ros_map

DATA = Path(__file__).resolve().parent / "data"
TB3 = DATA / "turtlebot3" / "map.yaml"
NAV2 = DATA / "nav2"
FAST_MAPS = [TB3, NAV2 / "tb3_sandbox.yaml", NAV2 / "map_circular.yaml"]
IMPORT_S, PEAK_MB = 15.0, 500.0

MEASURE = """
import json, sys, time
from pathlib import Path
from scenaug.common.maps.ros_import import ImportOptions, import_map
def peak_rss_mb():  # VmHWM: this process image's own peak (ru_maxrss keeps the forking parent's across exec)
    line = next(l for l in open("/proc/self/status") if l.startswith("VmHWM:"))
    return int(line.split()[1]) / 1024
t0 = time.perf_counter()
data = import_map(Path(sys.argv[1]), ImportOptions())
print(json.dumps({"seconds": time.perf_counter() - t0, "peak_mb": peak_rss_mb(),
                  "tasks": len(data["tasks"])}))
"""


def measure_import(path: Path, timeout_s: float = 120.0) -> dict[str, Any]:
    """Seconds, peak RSS (MB) and task count of one default import in a fresh interpreter."""
    done = subprocess.run([sys.executable, "-c", MEASURE, str(path)], capture_output=True, text=True, timeout=timeout_s)
    assert done.returncode == 0, done.stderr[-2000:]
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def room_in_unknown(folder: Path, side_cells: int = 4000) -> Path:
    """A side x side image at 5 cm (200 m square) of unknown cells holding one 8 x 6 m room."""
    px = np.full((side_cells, side_cells), 205, dtype=np.uint8)
    r0, c0 = side_cells // 2 - 60, side_cells // 2 - 80
    px[r0 : r0 + 120, c0 : c0 + 160] = 0
    px[r0 + 3 : r0 + 117, c0 + 3 : c0 + 157] = 254
    px[r0 + 40 : r0 + 80, c0 + 78 : c0 + 81] = 0  # a wall in the middle
    return write_ros_map(folder, px, "vast", ".png", origin=[-100.0, -100.0, 0.0], **MAP_SAVER_KEYS)


# ---------------------------------------------------------------- speed and memory


@pytest.mark.slow
@pytest.mark.parametrize("path", FAST_MAPS, ids=["turtlebot3", "tb3_sandbox", "map_circular"])
def test_the_canonical_384_square_maps_import_within_bounds(path: Path) -> None:
    got = measure_import(path)
    assert got["tasks"] == 20
    assert got["seconds"] <= IMPORT_S and got["peak_mb"] <= PEAK_MB, got  # 122-182 s before the crop and the grid draw


@pytest.mark.slow
def test_a_small_room_in_a_vast_unknown_image_imports_within_bounds(tmp_path: Path) -> None:
    got = measure_import(room_in_unknown(tmp_path))
    assert got["tasks"] == 20
    assert got["seconds"] <= IMPORT_S and got["peak_mb"] <= PEAK_MB, got  # was 40 s and 2.35 GB, then no pair


@pytest.mark.slow
def test_the_depot_imports_within_bounds() -> None:
    got = measure_import(NAV2 / "depot.yaml", timeout_s=300.0)
    assert got["tasks"] == 20
    assert got["seconds"] <= 2 * IMPORT_S and got["peak_mb"] <= PEAK_MB, got  # was 46 s and 1.5 GB


def test_the_crop_keeps_the_free_space_and_the_tasks_are_clear_and_solvable(tmp_path: Path) -> None:
    data = import_map(room_in_unknown(tmp_path, 600), ImportOptions(pairs=6))
    spec = parse_map(data, "vast")
    xmin, ymin, xmax, ymax = spec.bounds
    assert math.isclose(xmax - xmin, 7.7) and math.isclose(ymax - ymin, 5.7)  # the room inside its walls
    assert math.isclose(xmin, -100.0 + (300 - 80 + 3) * 0.05)  # still in the map's own frame
    for task in spec.tasks:
        assert spec.clearance(np.array([task.start_xy, task.goal_xy])).min() > ROBOT_RADIUS_M + TASK_MARGIN_M
        assert task.optimal_length_m is not None and task.optimal_length_m >= math.dist(task.start_xy, task.goal_xy) - 1e-5


# ---------------------------------------------------------------- map_server compatibility


def test_an_unknown_yaml_key_is_one_warning_not_a_refusal(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="scenaug.common.maps.occupancy"):
        grid = read_map_yaml(NAV2 / "map_circular.yaml")  # map_type: occupancy
    assert grid.state.shape == (384, 384)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [f"map yaml {NAV2 / 'map_circular.yaml'}: ignoring unknown key 'map_type'"]


def test_a_16_bit_png_reads_as_map_server_scales_it(tmp_path: Path) -> None:
    px8 = np.full((20, 30), 254, dtype=np.uint8)
    px8[5:9, 4:20] = 0
    px8[12:15, 2:6] = 205
    write_ros_map(tmp_path / "a", px8, "m", ".png", **MAP_SAVER_KEYS)
    (tmp_path / "b").mkdir()
    Image.fromarray(px8.astype(np.uint16) * 257).save(tmp_path / "b" / "m.png")  # 16-bit grey, same shades
    (tmp_path / "b" / "m.yaml").write_text((tmp_path / "a" / "m.yaml").read_text())
    with Image.open(tmp_path / "b" / "m.png") as img:
        assert img.mode.startswith("I")
    assert np.array_equal(read_map_yaml(tmp_path / "b" / "m.yaml").state, read_map_yaml(tmp_path / "a" / "m.yaml").state)


def test_a_rotated_origin_rotates_the_geometry(tmp_path: Path) -> None:
    px = np.full((60, 80), 254, dtype=np.uint8)
    px[:2, :] = px[-2:, :] = px[:, :2] = px[:, -2:] = 0
    px[20:, 38:41] = 0
    yaw = math.radians(30.0)
    path = write_ros_map(tmp_path, px, "turned", ".pgm", origin=[1.0, -2.0, yaw], **MAP_SAVER_KEYS)
    spec = parse_map(import_map(path, ImportOptions(pairs=4)), str(path))
    grid = read_map_yaml(path)
    c, s = math.cos(yaw), math.sin(yaw)
    rows, cols = np.indices(px.shape)
    u, v = (cols + 0.5) * 0.05, (60 - rows - 0.5) * 0.05
    world = np.stack([1.0 + c * u - s * v, -2.0 + s * u + c * v], axis=-1)
    gaps = spec.clearance(world.reshape(-1, 2)).reshape(px.shape)
    free = grid.state == 0
    assert (gaps[free] > 0).all() and (gaps[~free] < 0).all()  # each cell centre on its side, rotated
    xmin, ymin, xmax, ymax = spec.bounds
    box_corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]]) + 0.05 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
    assert (spec.clearance(box_corners) < 0).all()  # between the rotated image and the bounds: walled off
    for task in spec.tasks:
        assert spec.clearance(np.array([task.start_xy, task.goal_xy])).min() > ROBOT_RADIUS_M + TASK_MARGIN_M


def test_the_tasks_depend_on_the_maps_content_not_its_file_name(tmp_path: Path) -> None:
    for name in ("lab", "renamed"):
        (tmp_path / name).mkdir()
        for suffix in (".yaml", ".pgm"):
            text = (NAV2 / f"tb3_sandbox{suffix}").read_bytes()
            (tmp_path / name / f"{name}{suffix}").write_bytes(text.replace(b"tb3_sandbox", name.encode()))
    a = import_map(tmp_path / "lab" / "lab.yaml", ImportOptions(pairs=3))
    b = import_map(tmp_path / "renamed" / "renamed.yaml", ImportOptions(pairs=3))
    assert a["tasks"] == b["tasks"] and a["name"] != b["name"]


# ---------------------------------------------------------------- one conversion per fleet

CONVERT = """
import logging, sys, time
from pathlib import Path
logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
from scenaug.common.maps.catalog import load_map
go = Path(sys.argv[2])
deadline = time.monotonic() + 60
while not go.exists() and time.monotonic() < deadline:  # all start converting together
    time.sleep(0.01)
spec = load_map(sys.argv[1])
print(f"loaded {len(spec.tasks)} tasks", flush=True)
"""


@pytest.mark.slow
def test_processes_with_a_cold_cache_convert_a_map_once_and_the_others_wait(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    env = {**os.environ, "SCENAUG_CACHE": str(cache)}
    go = tmp_path / "go"
    procs = [
        subprocess.Popen([sys.executable, "-c", CONVERT, str(TB3), str(go)], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    go.touch()
    outs = [p.communicate(timeout=180) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-1500:] for _, err in outs]
    assert all(out.strip() == "loaded 20 tasks" for out, _ in outs)
    logs = "".join(err for _, err in outs)
    assert logs.count("converting it into") == 1, logs  # one conversion; the others waited or found it
    assert logs.count("waiting for another process that is converting it") >= 1, logs
    assert [p.name for p in cache.iterdir()] == [p.name for p in cache.glob("map-*.json")]  # no lock left


@pytest.mark.slow
def test_a_waiter_says_so_while_the_lock_is_held(tmp_path: Path) -> None:
    import fcntl

    from scenaug.common.maps.ros_import import cache_key

    cache = tmp_path / "cache"
    cache.mkdir()
    env = {**os.environ, "SCENAUG_CACHE": str(cache)}
    entry = cache / f"map-{cache_key(TB3, ImportOptions())[:12]}.json"
    with open(entry.with_name(entry.name + ".lock"), "a+b") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # as a converting process holds it
        go = tmp_path / "go"
        go.touch()
        proc = subprocess.Popen([sys.executable, "-c", CONVERT, str(TB3), str(go)], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        line = proc.stderr.readline()  # blocks until the waiter writes its line
        assert "waiting for another process that is converting it" in line and str(entry) in line
        assert proc.poll() is None  # still waiting
    out, err = proc.communicate(timeout=180)  # released without a file: the waiter converts it itself
    assert proc.returncode == 0 and out.strip() == "loaded 20 tasks" and "converting it into" in err


# ---------------------------------------------------------------- it trains by default


@pytest.mark.slow
def test_the_validation_draw_fits_a_small_map(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from scenaug.actors.evaluation.validation import validation_tasks

    monkeypatch.setenv("SCENAUG_CACHE", str(tmp_path / "cache"))
    tasks = validation_tasks(EnvConfig(map=str(TB3)), ValidationConfig())  # default min_distance_m = 3
    assert len(tasks) == 16 and all(math.dist(t.start_xy, t.goal_xy) >= 2.0 for _, t in tasks)
    with pytest.raises(MapError, match=r"validation\.clearance_margin_m") as err:
        validation_tasks(EnvConfig(map=str(TB3)), ValidationConfig(clearance_margin_m=3.0))
    assert "\n" not in str(err.value)
    assert load_map(str(TB3)).name == "map" and cache_dir() == tmp_path / "cache"


@pytest.mark.slow
def test_train_runs_by_default_on_the_turtlebot3_map(tmp_path: Path) -> None:
    from tests.deploy.test_own_map import TINY, run

    for suffix in (".yaml", ".pgm"):
        (tmp_path / f"map{suffix}").write_bytes((DATA / "turtlebot3" / f"map{suffix}").read_bytes())
    sets = [arg for key in [*TINY, "env.map=map.yaml"] for arg in ("--set", key)]
    trained = run(tmp_path, "train", "--config", "sac_saug", *sets, "--steps", "200", "--run-id", "r", "--run-dir", "runs")
    assert trained.returncode == 0, trained.stderr[-2000:]
    saved = json.loads((tmp_path / "runs" / "r" / "summary.json").read_text())
    assert saved["final_env_steps"] == 200 and saved["evaluations"] == 2
