"""Write office.pgm + office.yaml: a 20 x 20 m office floor at 5 cm (400 x 400 cells).

Deterministic (no random numbers): rooms either side of an east-west corridor,
a north-south corridor, doors of 1.0 m, desks, round pillars, a few single-cell
specks (what a SLAM map holds; ``--min-blob`` drops them) and an unknown
(grey) strip outside the building, as slam_toolbox leaves around a scan.

    python tests/common/data/make_office_map.py        # rewrites the two files beside it
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

RES_M = 0.05
SIZE = 400
WALL = 3  # cells: 15 cm walls
FREE_V, OCC_V, UNKNOWN_V = 254, 0, 205  # map_saver's values


def cells(metres: float) -> int:
    return int(round(metres / RES_M))


def office() -> np.ndarray:
    """Pixel values (row 0 = north edge): 254 free, 0 occupied, 205 unknown."""
    img = np.full((SIZE, SIZE), UNKNOWN_V, dtype=np.uint8)
    lo, hi = cells(0.5), SIZE - cells(0.5)  # the building: 0.5 m .. 19.5 m
    img[lo:hi, lo:hi] = FREE_V

    def wall_h(y_m: float, x0_m: float, x1_m: float) -> None:
        r = SIZE - cells(y_m)
        img[r - WALL // 2 - 1 : r + WALL // 2, cells(x0_m) : cells(x1_m)] = OCC_V

    def wall_v(x_m: float, y0_m: float, y1_m: float) -> None:
        c = cells(x_m)
        img[SIZE - cells(y1_m) : SIZE - cells(y0_m), c - WALL // 2 : c + WALL // 2 + 1] = OCC_V

    def box(x0_m: float, y0_m: float, x1_m: float, y1_m: float, value: int = OCC_V) -> None:
        img[SIZE - cells(y1_m) : SIZE - cells(y0_m), cells(x0_m) : cells(x1_m)] = value

    # outer walls
    wall_h(0.5, 0.5, 19.5), wall_h(19.5, 0.5, 19.5), wall_v(0.5, 0.5, 19.5), wall_v(19.5, 0.5, 19.5)
    # east-west corridor between y = 9 and y = 11, north-south corridor between x = 9 and x = 11
    door = 1.0
    for x0, x1 in ((0.5, 9.0), (11.0, 19.5)):
        for y in (9.0, 11.0):
            xs = np.linspace(x0, x1, 3)  # two rooms along each side
            for a, b in zip(xs[:-1], xs[1:]):
                mid = (a + b) / 2
                wall_h(y, a, mid - door / 2)
                wall_h(y, mid + door / 2, b)
    for y0, y1 in ((0.5, 9.0), (11.0, 19.5)):
        for x in (9.0, 11.0):
            wall_v(x, y0, y1)
    # room dividers (x = 4.75 and x = 15.25), a door in the north rooms' dividers
    for x in (4.75, 15.25):
        wall_v(x, 0.5, 9.0)
        wall_v(x, 11.0, 14.0)
        wall_v(x, 14.0 + door, 19.5)
    # desks, a meeting table, shelves
    for x0, y0 in ((1.5, 2.0), (1.5, 5.5), (5.8, 2.0), (5.8, 5.5), (12.0, 2.0), (16.3, 5.5)):
        box(x0, y0, x0 + 1.6, y0 + 0.8)
    box(13.0, 14.0, 15.0 - 0.6, 16.5)
    box(1.0, 18.4, 4.0, 19.0)
    box(16.0, 18.4, 19.0, 19.0)
    # round pillars in the corridors' crossing corners and the open-plan room
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    for cx, cy, r in ((7.0, 15.0, 0.25), (17.5, 15.0, 0.3), (2.5, 15.5, 0.2)):
        img[(xx + 0.5 - cells(cx)) ** 2 + (SIZE - yy - 0.5 - cells(cy)) ** 2 <= (r / RES_M) ** 2] = OCC_V
    # specks: single occupied cells in free space (laser noise)
    for x_m, y_m in ((3.3, 12.2), (7.7, 3.9), (13.1, 7.1), (17.9, 12.6), (10.2, 4.4), (10.1, 16.3)):
        img[SIZE - cells(y_m), cells(x_m)] = OCC_V
    return img


def main(out_dir: Path) -> None:
    Image.fromarray(office()).save(out_dir / "office.pgm")
    (out_dir / "office.yaml").write_text(
        "image: office.pgm\nresolution: 0.05\norigin: [-10.0, -10.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
    )


if __name__ == "__main__":
    main(Path(__file__).resolve().parent)
