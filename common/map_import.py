"""A ROS occupancy-grid map (YAML + image) as a scenaug map file, with seeded tasks.

``scenaug maps import lab.yaml --out lab.json`` and ``--set env.map=lab.yaml``
both come here. The grid is read with map_server's conventions
(:mod:`scenaug.common.occupancy`); its occupied cells become axis-aligned
``rect`` obstacles (the exact cover), the union's boundary becomes the map's
``walls`` (what the LiDAR casts against), the bounds are the image's extent
in the world, and ``pairs`` start/goal tasks are drawn by the suites'
generator (:func:`scenaug.common.suite_pairs.draw_pairs`: clear of obstacles
by the full-size robot radius + 0.1 m, solvable, seeded), each stored with
its optimal length::

    opts = ImportOptions(inflate_m=0.0, min_blob_cells=4, pairs=20, seed=0)
    data = import_map(Path("lab.yaml"), opts)        # the map file as a dict
    write_map(data, Path("lab.json"))                 # one obstacle, task or wall per line
    cached = cached_import(Path("lab.yaml"), opts)    # converted once: <cache>/lab-<hash12>.json

The cache key is the SHA-256 of the YAML's bytes, the image's bytes and the
options, so an edited map or option is converted again and an unchanged one
never is. The cache folder is ``$SCENAUG_CACHE``, else
``$XDG_CACHE_HOME/scenaug/maps``, else ``~/.cache/scenaug/maps``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import MapError
from scenaug.common.mapgen import map_text
from scenaug.common.maps import ROBOT_RADIUS_M, MapSpec, parse_map
from scenaug.common.occupancy import (
    UnknownAs, boundary_segments, clean, image_path, read_map_yaml, read_yaml, rectangles,
)
from scenaug.common.reachability import ClearanceGrid
from scenaug.common.runs import atomic_write_text
from scenaug.common.seeding import derive_rng
from scenaug.common.suite_pairs import draw_pairs
from scenaug.common.suites import optimal_length

TASK_MARGIN_M = 0.1
"""Tasks keep the robot radius plus this from every obstacle (``draw_pairs``' margin)."""
FORMAT_VERSION = 1
"""Part of the cache key: a change in how maps are converted invalidates old cache files."""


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


def geometry(occ: npt.NDArray[np.bool_], resolution_m: float, origin_xy: tuple[float, float]) -> dict[str, Any]:
    """The map file's ``bounds``, ``obstacles`` and ``walls`` for an occupied grid (row 0 the top).

    Rectangle (r0, c0, r1, c1) spans x in ox + [c0, c1] res and y in oy + [H - r1, H - r0] res;
    a wall in cell units (u, v) lies at (ox + u res, oy + v res)."""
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


def _free_part_extent(spec: MapSpec, src: str, radius_m: float) -> float:
    """Diagonal (m) of the bounding box of the largest free part that the robot with the task
    margin can stand in; MapError when there is no such part."""
    cell = 0.05
    grid = ClearanceGrid(spec, cell, radius_m + TASK_MARGIN_M + cell)
    labels = grid.labels(radius_m + TASK_MARGIN_M)
    if labels.max() < 0:
        raise MapError(
            f"map yaml {src}: no free region is large enough for the robot "
            f"(radius {radius_m:g} m + {TASK_MARGIN_M:g} m margin); check negate and the thresholds"
        )
    sizes = np.bincount(labels[labels >= 0].ravel())
    ii, jj = np.nonzero(labels == int(np.argmax(sizes)))
    return float(math.hypot((ii.max() - ii.min() + 1) * cell, (jj.max() - jj.min() + 1) * cell))


def import_map(yaml_path: Path, options: ImportOptions = ImportOptions()) -> dict[str, Any]:
    """The scenaug map file (a dict, as :func:`write_map` writes it) of a ROS map YAML."""
    grid = read_map_yaml(yaml_path)
    src = grid.source
    occ = grid.occupied(options.unknown)
    occ = clean(occ, options.min_blob_cells, options.inflate_m / grid.resolution_m)
    if occ.all():
        how = " (unknown cells count as occupied: try --unknown free)" if options.unknown == "occupied" else ""
        raise MapError(f"map yaml {src}: every cell is occupied{how}")
    name = yaml_path.stem
    h, w = occ.shape
    data: dict[str, Any] = {
        "name": name,
        "description": f"imported from {yaml_path.name}: {w} x {h} cells of {grid.resolution_m:g} m",
        **geometry(occ, grid.resolution_m, grid.origin_xy),
    }
    spec = parse_map({**data, "tasks": []}, src, options.robot_radius_m)
    extent = _free_part_extent(spec, src, options.robot_radius_m)
    hi = 0.7 * extent
    rng = derive_rng(options.seed, "map-import", name)
    tasks = draw_pairs(
        spec, options.pairs, rng, prefix="pair", robot_radius_m=options.robot_radius_m,
        margin_m=TASK_MARGIN_M, min_distance_m=min(1.5, hi / 2), max_distance_m=hi,
    )
    data["tasks"] = [
        {
            "name": task.name.replace("/", ""),
            "start": list(task.start_xy),
            "yaw_deg": round(math.degrees(task.start_yaw), 9),
            "goal": list(task.goal_xy),
            "optimal_length_m": round(optimal_length(spec, task, options.robot_radius_m), 5),
        }
        for task in tasks
    ]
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
    """The converted map file of ``yaml_path`` in the cache, converting it on the first call."""
    out = cache_dir() / f"{yaml_path.stem}-{cache_key(yaml_path, options)[:12]}.json"
    return out if out.is_file() else write_map(import_map(yaml_path, options), out)
