"""A ROS occupancy-grid map (YAML + image) as a scenaug map file, with seeded tasks.

``scenaug maps import lab.yaml --out lab.json`` and ``--set env.map=lab.yaml``
both come here. The grid is read with map_server's conventions
(:mod:`scenaug.common.maps.occupancy`) and cropped to its free cells' bounding box
(outside it every cell is occupied, so the crop's edge is a wall there too:
the free space is unchanged, and a small room in a large unknown image costs
what the room costs). Its occupied cells become ``rect`` obstacles (the exact
cover), the union's boundary becomes the map's ``walls`` (what the LiDAR
casts against), the bounds are the crop's extent in the world, and ``pairs``
start/goal tasks are drawn by the suites' generator
(:func:`scenaug.common.maps.suite_pairs.draw_pairs`, on the grid's free cells: clear
of obstacles by the full-size robot radius + 0.1 m, solvable, seeded by the
map's content, not its file name), each stored with its optimal length::

    opts = ImportOptions(inflate_m=0.0, min_blob_cells=4, pairs=20, seed=0)
    data = import_map(Path("lab.yaml"), opts)        # the map file as a dict
    write_map(data, Path("lab.json"))                 # one obstacle, task or wall per line
    cached = cached_import(Path("lab.yaml"), opts)    # converted once: <cache>/lab-<hash12>.json

A rotated origin (yaw != 0) rotates the geometry about the image's
lower-left corner: the rectangles become rotated ``rect`` obstacles, a ring
of occupied cells closes the grid's edge, and four triangles fill the
corners between the rotated grid and the axis-aligned bounds.

The cache key is the SHA-256 of the YAML's bytes, the image's bytes and the
options, so an edited map or option is converted again and an unchanged one
never is. The cache folder is ``$SCENAUG_CACHE``, else
``$XDG_CACHE_HOME/scenaug/maps``, else ``~/.cache/scenaug/maps``. Processes
that need one entry at once (the actors of one launch, cold cache) convert
it once: the first holds an exclusive ``fcntl`` lock on ``<entry>.lock``,
the others say in one line that they wait, then read its file.
Any import that runs past ``PROGRESS_AFTER_S`` logs what it is doing.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import MapError
from scenaug.common.maps.spec import ROBOT_RADIUS_M, map_text, parse_map
from scenaug.common.maps.occupancy import (
    UnknownAs, boundary_segments, clean, image_path, read_map_yaml, read_yaml, rectangles,
)
from scenaug.common.maps.occupancy import OccupancyGrid
from scenaug.common.runs import atomic_write_text
from scenaug.common.seeding import derive_rng
from scenaug.common.maps.suite_pairs import FreeCells, draw_pairs
from scenaug.common.maps.planning import optimal_length

log = logging.getLogger(__name__)

TASK_MARGIN_M = 0.1
"""Tasks keep the robot radius plus this from every obstacle (``draw_pairs``' margin)."""
FORMAT_VERSION = 2
"""Part of the cache key: a change in how maps are converted invalidates old cache files
(2: cropped to the free cells, tasks drawn on the grid and seeded by its content)."""
PROGRESS_AFTER_S = 2.0
"""An import still running after this many seconds logs each step (one line each)."""


@dataclass(frozen=True)
class ImportOptions:
    """How a grid becomes a map; every field is part of the cache key."""

    unknown: UnknownAs = "occupied"
    """What unknown cells (between the thresholds) count as: "occupied" (safe) or "free"."""
    inflate_m: float = 0.0
    """Grow the occupied cells by this many metres (after the speckle is dropped)."""
    min_blob_cells: int = 0
    """Drop 8-connected occupied blobs of fewer cells than this (laser speckle); 0 keeps all."""
    pairs: int = 20
    """Start/goal tasks drawn on the map."""
    seed: int = 0
    """Seed of the tasks' stream, ``derive_rng(seed, "map-import", name)``."""
    robot_radius_m: float = ROBOT_RADIUS_M
    """The full-size robot the tasks must fit."""

    def __post_init__(self) -> None:
        if self.unknown not in ("occupied", "free"):
            raise MapError(f"map import: unknown cells must count as 'occupied' or 'free', got {self.unknown!r}")
        if not (math.isfinite(self.inflate_m) and self.inflate_m >= 0):
            raise MapError(f"map import: --inflate must be a finite number of metres >= 0, got {self.inflate_m!r}")
        for key in ("min_blob_cells", "pairs", "seed"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise MapError(f"map import: {key} must be an integer >= 0, got {value!r}")
        if not (math.isfinite(self.robot_radius_m) and self.robot_radius_m > 0):
            raise MapError(f"map import: robot_radius_m must be > 0, got {self.robot_radius_m!r}")


def geometry(
    occ: npt.NDArray[np.bool_], resolution_m: float, origin_xy: tuple[float, float], yaw_rad: float = 0.0
) -> dict[str, Any]:
    """The map file's ``bounds``, ``obstacles`` and ``walls`` for an occupied grid (row 0 the top).

    Rectangle (r0, c0, r1, c1) spans x in ox + [c0, c1] res and y in oy + [H - r1, H - r0] res;
    a wall in cell units (u, v) lies at (ox + u res, oy + v res). With ``yaw_rad`` != 0 the
    grid, closed by a ring of occupied cells, is rotated about (ox, oy) (module docstring)."""
    if yaw_rad != 0.0:
        return _rotated_geometry(occ, resolution_m, origin_xy, yaw_rad)
    h, w = occ.shape
    ox, oy = origin_xy
    obstacles = [
        {
            "type": "rect",
            "center": [ox + (c0 + c1) / 2 * resolution_m, oy + (2 * h - r0 - r1) / 2 * resolution_m],
            "size": [(c1 - c0) * resolution_m, (r1 - r0) * resolution_m],
        }
        for r0, c0, r1, c1 in rectangles(occ)
    ]
    walls = [
        [ox + u0 * resolution_m, oy + v0 * resolution_m, ox + u1 * resolution_m, oy + v1 * resolution_m]
        for u0, v0, u1, v1 in boundary_segments(occ)
    ]
    return {"bounds": [ox, oy, ox + w * resolution_m, oy + h * resolution_m], "obstacles": obstacles, "walls": walls}


def _rotated_geometry(
    occ: npt.NDArray[np.bool_], resolution_m: float, origin_xy: tuple[float, float], yaw_rad: float
) -> dict[str, Any]:
    """:func:`geometry` of the grid rotated by ``yaw_rad`` about ``origin_xy``: the grid padded
    with a ring of occupied cells (so its edge is walled), every rectangle and wall rotated, the
    bounds the rotated ring's axis-aligned box, and the four corner triangles between them
    (left out where a right angle of yaw leaves none)."""
    ring = np.pad(np.asarray(occ, dtype=bool), 1, constant_values=True)
    h, w = ring.shape
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # The ring's lower-left corner sits one cell left of and below the grid's, in the grid frame.
    ox, oy = origin_xy[0] - resolution_m * (c - s), origin_xy[1] - resolution_m * (s + c)

    def world(u: float, v: float) -> list[float]:
        return [ox + c * u - s * v, oy + s * u + c * v]

    obstacles: list[dict[str, Any]] = [
        {
            "type": "rect",
            "center": world((c0 + c1) / 2 * resolution_m, (2 * h - r0 - r1) / 2 * resolution_m),
            "size": [(c1 - c0) * resolution_m, (r1 - r0) * resolution_m],
            "angle_deg": math.degrees(yaw_rad),
        }
        for r0, c0, r1, c1 in rectangles(ring)
    ]
    walls = [[*world(u0 * resolution_m, v0 * resolution_m), *world(u1 * resolution_m, v1 * resolution_m)]
             for u0, v0, u1, v1 in boundary_segments(ring)]
    corners = [world(0.0, 0.0), world(w * resolution_m, 0.0), world(w * resolution_m, h * resolution_m),
               world(0.0, h * resolution_m)]
    xs, ys = [p[0] for p in corners], [p[1] for p in corners]
    box = [min(xs), min(ys), max(xs), max(ys)]
    for k in range(4):  # edge k -> k+1 runs counter-clockwise: the triangle on its right is outside
        a, b = corners[k], corners[(k + 1) % 4]
        for q in ([b[0], a[1]], [a[0], b[1]]):  # the two box corners the edge's ends span
            cross = (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
            if cross < -2e-9:
                obstacles.append({"type": "polygon", "points": [a, q, b]})
    return {"bounds": box, "obstacles": obstacles, "walls": walls}


def _crop_box(free: npt.NDArray[np.bool_], margin: int) -> tuple[int, int, int, int]:
    """(r0, c0, r1, c1): the free cells' bounding box grown by ``margin`` cells, inside the grid."""
    rows, cols = np.flatnonzero(free.any(axis=1)), np.flatnonzero(free.any(axis=0))
    h, w = free.shape
    return (max(0, int(rows[0]) - margin), max(0, int(cols[0]) - margin),
            min(h, int(rows[-1]) + 1 + margin), min(w, int(cols[-1]) + 1 + margin))


def _cropped_frame(grid: OccupancyGrid, h: int, box: tuple[int, int, int, int]) -> tuple[float, float]:
    """World position of the lower-left corner of rows r0..r1-1, cols c0..c1-1 of an h-row grid."""
    r0, c0, r1, c1 = box
    u, v = c0 * grid.resolution_m, (h - r1) * grid.resolution_m
    c, s = math.cos(grid.yaw_rad), math.sin(grid.yaw_rad)
    return grid.origin_xy[0] + c * u - s * v, grid.origin_xy[1] + s * u + c * v


def content_digest(grid: OccupancyGrid, unknown: UnknownAs) -> str:
    """SHA-256 (hex) of what the map is, not what its file is called: the cell states, the
    resolution, the origin and yaw, and how unknown cells count. The tasks' seed derives from it."""
    digest = hashlib.sha256()
    digest.update(json.dumps([list(grid.state.shape), grid.resolution_m, list(grid.origin_xy), grid.yaw_rad, unknown]).encode())
    digest.update(np.ascontiguousarray(grid.state).tobytes())
    return digest.hexdigest()


class _Progress:
    """Logs each step of an import once it has run for ``PROGRESS_AFTER_S`` (one line each)."""

    def __init__(self, src: str) -> None:
        self.src, self.t0, self.last = src, time.perf_counter(), -math.inf

    def __call__(self, what: str) -> None:
        now = time.perf_counter()
        if now - self.t0 >= PROGRESS_AFTER_S and now - self.last >= 1.0:  # at most a line a second
            log.info("map import %s: %s (%.1f s)", self.src, what, now - self.t0)
            self.last = now


def import_map(
    yaml_path: Path, options: ImportOptions = ImportOptions(), progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """The scenaug map file (a dict, as :func:`write_map` writes it) of a ROS map YAML.

    ``progress`` (default: log lines after ``PROGRESS_AFTER_S``) hears each step."""
    grid = read_map_yaml(yaml_path)
    src = grid.source
    say = progress if progress is not None else _Progress(src)
    occ = grid.occupied(options.unknown)
    if occ.all():
        how = " (unknown cells count as occupied: try --unknown free)" if options.unknown == "occupied" else ""
        raise MapError(f"map yaml {src}: every cell is occupied{how}")
    # Crop to the free cells' box, plus a margin where every cell is occupied: a blob of fewer
    # than min_blob cells that reaches the margin is joined to it, so its size is read right.
    h_full = occ.shape[0]
    box = _crop_box(~occ, max(1, options.min_blob_cells))
    occ = clean(occ[box[0] : box[2], box[1] : box[3]], options.min_blob_cells, options.inflate_m / grid.resolution_m)
    if occ.all():
        raise MapError(f"map yaml {src}: every cell is occupied once inflated by {options.inflate_m:g} m")
    inner = _crop_box(~occ, 0)  # inflation may have shrunk the free box
    occ = occ[inner[0] : inner[2], inner[1] : inner[3]]
    box = (box[0] + inner[0], box[1] + inner[1], box[0] + inner[2], box[1] + inner[3])
    origin = _cropped_frame(grid, h_full, box)
    name = yaml_path.stem
    h, w = occ.shape
    hf, wf = grid.state.shape
    say(f"cropped {wf} x {hf} cells to the free part's {w} x {h}")
    data: dict[str, Any] = {
        "name": name,
        "description": f"imported from {yaml_path.name}: {wf} x {hf} cells of {grid.resolution_m:g} m"
                       + (f", cropped to {w} x {h}" if (w, h) != (wf, hf) else ""),
        **geometry(occ, grid.resolution_m, origin, grid.yaw_rad),
    }
    spec = parse_map({**data, "tasks": []}, src, options.robot_radius_m)
    say(f"{len(data['obstacles'])} rectangles, {len(data['walls'])} wall segments")
    free = FreeCells(occ, grid.resolution_m, origin, grid.yaw_rad)
    extent = free.largest_part_extent(options.robot_radius_m + TASK_MARGIN_M)
    if extent <= 0.0:
        raise MapError(
            f"map yaml {src}: no free region is large enough for the robot "
            f"(radius {options.robot_radius_m:g} m + {TASK_MARGIN_M:g} m margin); check negate and the thresholds"
        )
    hi = 0.7 * extent
    rng = derive_rng(options.seed, "map-import", content_digest(grid, options.unknown)[:16])
    tasks = draw_pairs(
        spec, options.pairs, rng, prefix="pair", robot_radius_m=options.robot_radius_m,
        margin_m=TASK_MARGIN_M, min_distance_m=min(1.5, hi / 2), max_distance_m=hi, free=free,
        progress=lambda k: say(f"drew task {k}/{options.pairs}"),
    )
    data["tasks"] = []
    for k, task in enumerate(tasks):
        data["tasks"].append({
            "name": task.name.replace("/", ""),
            "start": list(task.start_xy),
            "yaw_deg": round(math.degrees(task.start_yaw), 9),
            "goal": list(task.goal_xy),
            "optimal_length_m": round(optimal_length(spec, task, options.robot_radius_m), 5),
        })
        say(f"optimal length of task {k + 1}/{len(tasks)}")
    return data


def write_map(data: dict[str, Any], out: Path) -> Path:
    """Write the map file atomically (a uniquely named temp file beside it, then renamed)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, map_text(data))
    return out


def cache_dir() -> Path:
    """``$SCENAUG_CACHE``, else ``$XDG_CACHE_HOME/scenaug/maps``, else ``~/.cache/scenaug/maps``."""
    if os.environ.get("SCENAUG_CACHE"):
        return Path(os.environ["SCENAUG_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "scenaug" / "maps"


def cache_key(yaml_path: Path, options: ImportOptions) -> str:
    """SHA-256 (hex) of the YAML bytes, the image bytes, the options and FORMAT_VERSION."""
    image = image_path(yaml_path, read_yaml(yaml_path))
    digest = hashlib.sha256()
    for part in (yaml_path.read_bytes(), image.read_bytes(), json.dumps([FORMAT_VERSION, asdict(options)]).encode()):
        digest.update(len(part).to_bytes(8, "little"))
        digest.update(part)
    return digest.hexdigest()


def cached_import(yaml_path: Path, options: ImportOptions = ImportOptions()) -> Path:
    """The converted map file of ``yaml_path`` in the cache, converting it on the first call.

    One conversion per entry across processes: the converter holds an exclusive ``fcntl``
    lock on ``<entry>.lock``; another process that finds it held says so in one line, waits
    for it, then finds the file written (the file is checked again under the lock)."""
    out = cache_dir() / f"{yaml_path.stem}-{cache_key(yaml_path, options)[:12]}.json"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    lock_path = out.with_name(out.name + ".lock")
    with open(lock_path, "a+b") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("map %s: waiting for another process that is converting it (%s)", yaml_path, out)
            fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if out.is_file():  # the other process wrote it while this one waited
                return out
            log.info("map %s: converting it into %s (once; the cache keeps it)", yaml_path, out)
            write_map(import_map(yaml_path, options), out)
            lock_path.unlink(missing_ok=True)  # whoever waits on it rechecks the file under the lock
            return out
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
