"""ROS occupancy grids: map_server's YAML conventions, the exact rectangle cover, the boundary."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from scenaug.common.errors import MapError
from scenaug.common.maps.occupancy import FREE, OCCUPIED, UNKNOWN, boundary_segments, clean, read_map_yaml, rectangles
from tests.ros_maps import write_ros_map


def write_map(folder: Path, pixels: np.ndarray, image: str = "m.png", **yaml_keys: object) -> Path:
    """``folder/m.yaml`` and its image at 0.5 m per cell, plus ``yaml_keys`` (the map defaults otherwise)."""
    stem, suffix = image.rsplit(".", 1)
    return write_ros_map(folder, pixels, stem, f".{suffix}", **{"resolution": 0.5, **yaml_keys})


def random_grids() -> list[np.ndarray]:
    rng = np.random.default_rng(1234)
    grids = [np.zeros((1, 1), bool), np.ones((1, 1), bool), np.ones((5, 7), bool), np.zeros((4, 3), bool)]
    for _ in range(60):
        h, w = rng.integers(1, 40, size=2)
        density = rng.uniform(0.05, 0.95)
        grid = rng.random((h, w)) < density
        if rng.random() < 0.5:  # blocky grids: many equal runs on consecutive rows to stack
            grid = np.repeat(np.repeat(grid[: (h + 3) // 4, : (w + 3) // 4], 4, axis=0), 4, axis=1)[:h, :w]
        grids.append(grid)
    return grids


@pytest.mark.parametrize("grid", random_grids())
def test_the_rectangles_cover_the_occupied_cells_exactly_once(grid: np.ndarray) -> None:
    cover = np.zeros(grid.shape, dtype=np.int32)
    for r0, c0, r1, c1 in rectangles(grid):
        assert 0 <= r0 < r1 <= grid.shape[0] and 0 <= c0 < c1 <= grid.shape[1]
        cover[r0:r1, c0:c1] += 1
    np.testing.assert_array_equal(cover, grid.astype(np.int32))  # every occupied cell once, no free cell


def test_equal_runs_on_consecutive_rows_become_one_rectangle() -> None:
    grid = np.zeros((6, 8), bool)
    grid[1:5, 2:6] = True  # a 4 x 4 block: 4 equal row runs
    grid[0, 0:3] = True  # a run above it with other columns stays apart
    assert rectangles(grid) == [(0, 0, 1, 3), (1, 2, 5, 6)]


@pytest.mark.parametrize("grid", random_grids()[:30])
def test_the_boundary_is_every_occupied_free_cell_side_directed_free_on_the_left(grid: np.ndarray) -> None:
    """Split into unit sides, the segments are exactly the sides between an occupied and a free
    cell (image border sides excluded), each once, with the free cell on the left.

    Cell (r, c) spans x in [c, c + 1], y in [H - 1 - r, H - r] (cell units)."""
    h, w = grid.shape
    expected = set()
    for r in range(h):
        for c in range(w):
            if r + 1 < h and grid[r, c] != grid[r + 1, c]:  # side y = H - 1 - r, the upper cell on the left going east
                a, b = (float(c), float(h - 1 - r)), (float(c + 1), float(h - 1 - r))
                expected.add((a, b) if not grid[r, c] else (b, a))
            if c + 1 < w and grid[r, c] != grid[r, c + 1]:  # side x = c + 1, the west cell on the left going north
                a, b = (float(c + 1), float(h - 1 - r)), (float(c + 1), float(h - r))
                expected.add((a, b) if not grid[r, c] else (b, a))
    got = []
    for x0, y0, x1, y1 in boundary_segments(grid):
        n = int(round(abs(x1 - x0) + abs(y1 - y0)))
        assert x0 == x1 or y0 == y1
        sx, sy = (x1 - x0) / n, (y1 - y0) / n
        got += [((x0 + k * sx, y0 + k * sy), (x0 + (k + 1) * sx, y0 + (k + 1) * sy)) for k in range(n)]
    assert len(got) == len(set(got))
    assert set(got) == expected


def test_boundary_segments_are_maximal_and_run_clockwise_round_an_obstacle() -> None:
    grid = np.zeros((4, 6), bool)
    grid[1:3, 1:5] = True  # x in [1, 5], y in [1, 3]: 4 segments, not 12 unit sides
    assert set(boundary_segments(grid)) == {(5.0, 1.0, 1.0, 1.0), (1.0, 3.0, 5.0, 3.0), (1.0, 1.0, 1.0, 3.0), (5.0, 3.0, 5.0, 1.0)}


# ------------------------------------------------------------ conventions


def test_trinary_thresholds_are_strict_and_negate_flips_the_probability(tmp_path: Path) -> None:
    """p = (255 - v)/255: occupied iff p > occupied_thresh, free iff p < free_thresh, else unknown."""
    # p(127) = 0.50196 > 0.5; p(128) = 0.498 (unknown); p(204) = 0.2 (not < 0.2); p(205) = 0.196
    values = np.array([[0, 127, 128, 204, 205, 255]], dtype=np.uint8)
    grid = read_map_yaml(write_map(tmp_path / "a", values, occupied_thresh=0.5, free_thresh=0.2))
    assert grid.state.tolist() == [[OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, FREE, FREE]]
    negated = read_map_yaml(write_map(tmp_path / "b", values, occupied_thresh=0.5, free_thresh=0.2, negate=1))
    assert negated.state.tolist() == [[FREE, UNKNOWN, OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED]]


def test_map_saver_defaults_and_scale_mode_read_like_trinary(tmp_path: Path) -> None:
    values = np.array([[0, 205, 254]], dtype=np.uint8)  # what map_saver writes: occupied, unknown, free
    for mode in ("trinary", "scale"):
        grid = read_map_yaml(write_map(tmp_path / mode, values, mode=mode))
        assert grid.state.tolist() == [[OCCUPIED, UNKNOWN, FREE]]
    assert read_map_yaml(write_map(tmp_path / "u", values)).occupied("free").tolist() == [[True, False, False]]
    assert read_map_yaml(write_map(tmp_path / "v", values)).occupied().tolist() == [[True, True, False]]


def test_colour_images_use_the_mean_of_rgb_and_ignore_alpha(tmp_path: Path) -> None:
    rgba = np.zeros((1, 2, 4), dtype=np.uint8)
    rgba[0, 0] = (255, 255, 0, 0)  # mean 170: p = 0.333 -> unknown (alpha 0 does not matter)
    rgba[0, 1] = (255, 255, 255, 10)  # mean 255: free
    grid = read_map_yaml(write_map(tmp_path / "c", rgba))
    assert grid.state.tolist() == [[UNKNOWN, FREE]]


def test_a_palette_image_reads_its_colours_mean(tmp_path: Path) -> None:
    img = Image.new("P", (2, 1))
    img.putpalette([0, 255, 0, 255, 255, 255] + [0] * 762)  # 0 green: mean 85, occupied (luminance 150 would not be)
    img.putpixel((1, 0), 1)
    (tmp_path / "p").mkdir()
    img.save(tmp_path / "p" / "m.png")
    (tmp_path / "p" / "m.yaml").write_text("image: m.png\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\n")
    assert read_map_yaml(tmp_path / "p" / "m.yaml").state.tolist() == [[OCCUPIED, FREE]]


def test_row_zero_is_the_top_and_the_origin_offsets_the_cells(tmp_path: Path) -> None:
    """Cell (r, c) of an H-row image covers x in ox + [c, c+1] res, y in oy + [H-1-r, H-r] res."""
    from scenaug.common.maps.ros_import import geometry

    pixels = np.full((3, 4), 254, dtype=np.uint8)
    pixels[0, 1] = 0  # the top row, second column
    grid = read_map_yaml(write_map(tmp_path / "o", pixels, resolution=0.5, origin="[-1.0, 2.0, 0.0]"))
    assert grid.bounds == (-1.0, 2.0, 1.0, 3.5)
    geo = geometry(grid.occupied(), grid.resolution_m, grid.origin_xy)
    # x in -1 + [1, 2] * 0.5 = [-0.5, 0], y in 2 + [2, 3] * 0.5 = [3, 3.5]
    assert geo["obstacles"] == [{"type": "rect", "center": [-0.25, 3.25], "size": [0.5, 0.5]}]
    assert geo["bounds"] == [-1.0, 2.0, 1.0, 3.5]


def test_the_image_path_is_relative_to_the_yaml_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_map(tmp_path / "maps" / "lab", np.full((2, 2), 254, dtype=np.uint8))
    monkeypatch.chdir(tmp_path)
    assert read_map_yaml(path.relative_to(tmp_path)).state.shape == (2, 2)


@pytest.mark.parametrize(
    ("keys", "message"),
    [
        ({"resolution": 0}, "resolution: must be in (0, inf], got 0"),
        ({"resolution": -0.05}, "resolution: must be in (0, inf]"),
        ({"resolution": "fine"}, "resolution: expected a number, got 'fine'"),
        ({"mode": "raw"}, "mode: 'raw' is not supported (supported: trinary, scale)"),
        ({"negate": 2}, "negate: expected 0 or 1, got 2"),
        ({"free_thresh": 0.9}, "free_thresh 0.9 is above occupied_thresh 0.65"),
        ({"image": "gone.pgm"}, "gone.pgm: no such file"),
        ({"origni": "[0, 0, 0]", "origin": None}, "missing key 'origin'"),  # after a warning: did you mean 'origin'?
    ],
)
def test_bad_yaml_is_one_line_naming_the_problem(tmp_path: Path, keys: dict[str, object], message: str) -> None:
    path = write_map(tmp_path, np.full((2, 2), 254, dtype=np.uint8))
    text = path.read_text()
    for key, value in keys.items():
        lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key}:")]
        text = "\n".join([*lines, *([f"{key}: {value}"] if value is not None else [])]) + "\n"
    path.write_text(text)
    with pytest.raises(MapError) as err:
        read_map_yaml(path)
    assert message in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------- clean


def test_min_blob_drops_small_8_connected_blobs_then_inflate_grows_by_distance() -> None:
    grid = np.zeros((9, 9), bool)
    grid[1, 1] = True  # a speck of 1
    grid[4, 4] = grid[5, 5] = True  # 2 cells touching at a corner: one 8-connected blob of 2
    kept = clean(grid, min_blob_cells=2)
    assert not kept[1, 1] and kept[4, 4] and kept[5, 5] and kept.sum() == 2
    grown = clean(grid, min_blob_cells=2, inflate_cells=1.0)
    # cells whose centre is within 1 cell of (4, 4) or (5, 5): the two plus their 4-neighbours
    expected = np.zeros_like(grid)
    for r, c in ((4, 4), (5, 5)):
        for dr, dc in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
            expected[r + dr, c + dc] = True
    np.testing.assert_array_equal(grown, expected)
    assert clean(grid, inflate_cells=1.5)[3, 3]  # sqrt(2) <= 1.5: the diagonal neighbour too
