"""`scenaug maps import` and `scenaug maps show` on a ROS map, through the real CLI entry point."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from scenaug.common.maps.catalog import load_map
from scenaug.deploy.cli import main
from tests.ros_maps import MAP_SAVER_KEYS, write_ros_map


def write_lab(folder: Path, pixels: np.ndarray) -> Path:
    return write_ros_map(folder, pixels, "lab", **MAP_SAVER_KEYS, mode="trinary")


def lab_pixels() -> np.ndarray:
    """A 4 x 3 m lab: outer walls, a pillar, a speck (value 0 = occupied, 254 = free)."""
    px = np.full((60, 80), 254, dtype=np.uint8)
    px[:2, :] = px[-2:, :] = px[:, :2] = px[:, -2:] = 0
    px[25:35, 30:40] = 0
    px[10, 60] = 0
    return px


def test_import_writes_a_map_that_loads_and_says_what_it_holds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = write_lab(tmp_path, lab_pixels())
    out = tmp_path / "out" / "lab.json"
    argv = ["maps", "import", str(source), "--out", str(out), "--pairs", "3", "--min-blob", "2", "--seed", "1"]
    assert main(argv) == 0
    spec = load_map(out)
    assert len(spec.tasks) == 3 and all(t.optimal_length_m for t in spec.tasks)
    # the speck dropped, the outer walls cropped away (the bounds are the walls there): the pillar is left
    assert len(spec.obstacles) == 1 and spec.bounds == pytest.approx((0.1, 0.1, 3.9, 2.9))
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"wrote {out}: lab 3.8 x 2.8 m, 1 rectangles, ") and " 3 tasks (converted in " in line


def test_show_draws_the_yaml_itself(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SCENAUG_CACHE", str(tmp_path / "cache"))
    source = write_lab(tmp_path, lab_pixels())
    png = tmp_path / "lab.png.out.png"
    assert main(["maps", "show", str(source), "--png", str(png), "--px-per-m", "40"]) == 0
    with Image.open(png) as img:
        pixels = np.asarray(img.convert("RGB"))
    # the pillar (x 1.5..2 m, y 1.25..1.75 m) is drawn grey at 40 px/m inside the 30 px margin; the map is
    # cropped to its free cells, x 0.1..3.9 m, y 0.1..2.9 m
    assert tuple(pixels[30 + int((2.9 - 1.5) * 40), 30 + int((1.75 - 0.1) * 40)]) == (150, 150, 150)
    assert len(list((tmp_path / "cache").iterdir())) == 1


@pytest.mark.parametrize("case", ["missing image", "all occupied", "not a yaml"])
def test_bad_input_is_exit_2_and_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    px = lab_pixels() if case != "all occupied" else np.zeros((20, 20), dtype=np.uint8)
    source = write_lab(tmp_path, px)
    if case == "missing image":
        (tmp_path / "lab.png").unlink()
    arg = str(source) if case != "not a yaml" else str(tmp_path / "lab.png")
    assert main(["maps", "import", arg, "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    expected = {"missing image": "lab.png: no such file", "all occupied": "every cell is occupied",
                "not a yaml": "maps import: give a ROS map .yaml file"}[case]
    assert err.startswith("scenaug maps: error: ") and expected in err
    assert not (tmp_path / "x.json").exists()
