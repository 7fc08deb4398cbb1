"""ROS occupancy grids (map_server / slam_toolbox YAML + image) as exact rectangles and walls.

A ROS map is a YAML file next to a PGM or PNG image. This module reads it
with map_server's conventions and turns its occupied cells into geometry
that scenaug's maps hold, with no approximation::

    grid = read_map_yaml(Path("lab.yaml"))                  # OccupancyGrid: state (H, W), resolution, origin
    occ = grid.occupied(unknown="occupied")                 # bool (H, W); row 0 is the image's TOP row
    occ = clean(occ, min_blob_cells=4, inflate_cells=2.0)   # speckle dropped, then grown
    rects = rectangles(occ)                                 # [(r0, c0, r1, c1), ...]: rows r0..r1-1, cols c0..c1-1
    walls = boundary_segments(occ)                          # the union's boundary, in cell units

Conventions (map_server's ``map_io``). A pixel of value v in [0, 255]
(the mean of R, G, B for a colour image; alpha ignored) has occupancy
probability p = (255 - v) / 255, or p = v / 255 with ``negate: 1``. In
``trinary`` mode (the default) a cell is occupied if p > occupied_thresh,
free if p < free_thresh, unknown otherwise. ``scale`` mode differs from
trinary only in the values it would publish between the thresholds, so its
occupancy is the same three-way split here; ``raw`` mode publishes v itself
as a probability and is refused. A 16-bit grey image reads as map_server
(GraphicsMagick) reads it, scaled to 8 bits: v = round(v16 / 257). A key
map_server does not read (``map_type`` is common) is one warning line, not an
error. ``origin: [x, y, yaw]`` is the world pose of the image's lower-left
corner: the image is rotated by yaw about that corner. The image's row 0 is
its top, so cell (r, c) of an H-row image covers, in the image's own frame
(the world frame when yaw = 0),

    x in origin_x + [c, c + 1] * res,   y in origin_y + [H - 1 - r, H - r] * res.

:func:`rectangles` covers the occupied cells exactly: each row splits into
maximal runs [c0, c1), and a run repeated with the same columns on
consecutive rows r0..r1-1 becomes one rectangle. Every occupied cell lies in
exactly one rectangle, and no free cell in any.
"""

from __future__ import annotations

import difflib
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import MapError

UnknownAs = Literal["occupied", "free"]
Rect = tuple[int, int, int, int]
"""(r0, c0, r1, c1): image rows r0..r1-1 and columns c0..c1-1."""
CellSegment = tuple[float, float, float, float]
"""(x0, y0, x1, y1) in cell units: x = column, y = H - row (the image's bottom edge is y = 0)."""

OCCUPIED, FREE, UNKNOWN = 1, 0, -1
MODES = ("trinary", "scale")
YAML_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OccupancyGrid:
    """One ROS map: cell states (H, W) int8 (1 occupied, 0 free, -1 unknown), row 0 the top."""

    state: npt.NDArray[np.int8]
    resolution_m: float
    """Side of one cell in metres."""
    origin_xy: tuple[float, float]
    """World position of the image's lower-left corner."""
    source: str
    """The YAML file, for messages."""
    yaw_rad: float = 0.0
    """The image's rotation about its lower-left corner (``origin[2]``)."""

    def occupied(self, unknown: UnknownAs = "occupied") -> npt.NDArray[np.bool_]:
        """(H, W) bool: occupied cells, and the unknown ones when ``unknown`` is "occupied"."""
        if unknown not in ("occupied", "free"):
            raise MapError(f"{self.source}: unknown cells must count as 'occupied' or 'free', got {unknown!r}")
        occ = self.state == OCCUPIED
        return occ | (self.state == UNKNOWN) if unknown == "occupied" else occ

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the image in its own frame (the world's when yaw = 0)."""
        h, w = self.state.shape
        x0, y0 = self.origin_xy
        return x0, y0, x0 + w * self.resolution_m, y0 + h * self.resolution_m


def classify(value: npt.NDArray[np.float64], negate: bool, occupied_thresh: float, free_thresh: float) -> npt.NDArray[np.int8]:
    """Cell states from pixel values v in [0, 255]: p = (255 - v)/255 (v/255 if ``negate``);
    1 where p > occupied_thresh, 0 where p < free_thresh, -1 between."""
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    state = np.full(value.shape, UNKNOWN, dtype=np.int8)
    state[p > occupied_thresh] = OCCUPIED
    state[p < free_thresh] = FREE
    return state


def _number(src: str, key: str, value: Any, lo: float, hi: float) -> float:
    """A finite number in (lo, hi], else one MapError line naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapError(f"map yaml {src}: {key}: expected a number, got {value!r}")
    if not lo < float(value) <= hi:
        raise MapError(f"map yaml {src}: {key}: must be in ({lo:g}, {hi:g}], got {value!r}")
    return float(value)


def read_yaml(path: Path) -> dict[str, Any]:
    import yaml  # local: only importing a ROS map needs PyYAML

    if not path.is_file():
        raise MapError(f"map yaml {path}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MapError(f"map yaml {path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise MapError(f"map yaml {path}: invalid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise MapError(f"map yaml {path}: expected a mapping with keys {', '.join(YAML_KEYS)}")
    return data


def _origin(src: str, raw: Any) -> tuple[float, float, float]:
    """(x, y, yaw) with yaw wrapped to (-pi, pi]; a multiple of 2 pi reads as exactly 0."""
    if not isinstance(raw, list) or len(raw) not in (2, 3):
        raise MapError(f"map yaml {src}: origin: expected [x, y, yaw], got {raw!r}")
    x, y, yaw = (_number(src, f"origin[{k}]", v, -math.inf, math.inf) for k, v in enumerate([*raw, 0.0][:3]))
    wrapped = math.atan2(math.sin(yaw), math.cos(yaw))
    return x, y, 0.0 if abs(wrapped) < 1e-12 else wrapped


def image_path(path: Path, data: dict[str, Any]) -> Path:
    """The YAML's ``image`` (relative to the YAML's folder unless absolute); MapError if it is
    not a file name or no such file exists."""
    if not isinstance(data.get("image"), str) or not data["image"]:
        raise MapError(f"map yaml {path}: image: expected a file name, got {data.get('image')!r}")
    image = Path(data["image"]) if Path(data["image"]).is_absolute() else path.parent / data["image"]
    if not image.is_file():
        raise MapError(f"map yaml {path}: image {image}: no such file")
    return image


def _pixels(src: str, image: Path) -> npt.NDArray[np.float64]:
    """The image's values in [0, 255] as float64 (H, W): grey as is, colour as the mean of R, G, B,
    16-bit grey scaled to 8 bits as GraphicsMagick's ScaleQuantumToChar does, (v16 + 128) // 257."""
    from PIL import Image, UnidentifiedImageError  # local: only importing a ROS map needs it

    try:
        with Image.open(image) as img:
            bands = img.getbands()
            if img.mode.startswith("I;16") or img.mode == "I":  # a 16-bit PNG opens as I;16 (or I)
                wide = np.asarray(img, dtype=np.int64)
                if wide.min() < 0 or wide.max() > 65535:
                    raise MapError(f"map yaml {src}: image {image}: {img.mode} pixels outside 0..65535")
                return ((wide + 128) // 257).astype(np.float64)
            if img.mode == "F":
                raise MapError(f"map yaml {src}: image {image}: {img.mode} pixels are not 8- or 16-bit grey or colour")
            colour = len(bands) >= 3 or img.mode == "P"  # a palette image: the mean of its colours' R, G, B
            arr = np.asarray(img.convert("RGBA" if "A" in bands else ("RGB" if colour else "L")), dtype=np.float64)
    except (OSError, UnidentifiedImageError) as exc:
        raise MapError(f"map yaml {src}: image {image}: cannot read: {exc}") from None
    return arr[..., :3].mean(axis=-1) if arr.ndim == 3 else arr


def read_map_yaml(path: Path) -> OccupancyGrid:
    """Read a map_server YAML and its image (path relative to the YAML's folder)."""
    src = str(path)
    data = read_yaml(path)
    unknown = [str(k) for k in data if k not in YAML_KEYS]
    if unknown:  # map_server ignores keys it does not read (map_type is common): one line, not a refusal
        close = [f"{k!r} (did you mean {m[0]!r}?)" if (m := difflib.get_close_matches(k, YAML_KEYS, n=1)) else repr(k)
                 for k in unknown]
        log.warning("map yaml %s: ignoring unknown key%s %s", src, "s" if len(unknown) > 1 else "", ", ".join(close))
    for key in ("image", "resolution", "origin"):
        if key not in data:
            raise MapError(f"map yaml {src}: missing key {key!r}")
    resolution = _number(src, "resolution", data["resolution"], 0.0, math.inf)
    occ_th = _number(src, "occupied_thresh", data.get("occupied_thresh", 0.65), 0.0, 1.0)
    free_th = _number(src, "free_thresh", data.get("free_thresh", 0.196), 0.0, 1.0)
    if free_th > occ_th:
        raise MapError(f"map yaml {src}: free_thresh {free_th:g} is above occupied_thresh {occ_th:g}")
    negate = data.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(f"map yaml {src}: negate: expected 0 or 1, got {negate!r}")
    mode = data.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(f"map yaml {src}: mode: {mode!r} is not supported (supported: {', '.join(MODES)})")
    x, y, yaw = _origin(src, data["origin"])
    state = classify(_pixels(src, image_path(path, data)), bool(negate), occ_th, free_th)
    return OccupancyGrid(state, resolution, (x, y), src, yaw)


# ------------------------------------------------------------- geometry


def clean(occupied: npt.NDArray[np.bool_], min_blob_cells: int = 0, inflate_cells: float = 0.0) -> npt.NDArray[np.bool_]:
    """Drop 8-connected occupied blobs of fewer than ``min_blob_cells`` cells (speckle), then
    grow what is left: a free cell whose centre lies within ``inflate_cells`` cell sides of an
    occupied cell's centre becomes occupied (Euclidean distance between centres)."""
    from scipy import ndimage  # local: the rest of the module is plain numpy

    occ = np.asarray(occupied, dtype=bool).copy()
    if min_blob_cells > 1 and occ.any():
        labels, count = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        small = sizes < min_blob_cells
        small[0] = False  # label 0 is the free space
        occ[small[labels]] = False
    if inflate_cells > 0 and occ.any():
        dist = ndimage.distance_transform_edt(~occ)
        occ |= dist <= inflate_cells + 1e-9
    return occ


def _runs(line: npt.NDArray[np.bool_]) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The maximal True runs [s, e) of each row of a 2-D bool array, in row-major order:
    (rows (N,), spans (N, 2) of [s, e))."""
    padded = np.zeros((line.shape[0], line.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = line
    step = np.diff(padded, axis=1)
    rows, starts = np.nonzero(step == 1)
    ends = np.nonzero(step == -1)[1]
    return rows, np.stack([starts, ends], axis=1)


def rectangles(occupied: npt.NDArray[np.bool_]) -> list[Rect]:
    """The exact cover of the occupied cells by rectangles (module docstring): row runs, then
    a run with the same (c0, c1) on consecutive rows merged into one. Sorted by (r0, c0).

    >>> rectangles(np.array([[1, 1, 0], [1, 1, 0], [0, 1, 1]], dtype=bool))
    [(0, 0, 2, 2), (2, 1, 3, 3)]
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise ValueError(f"rectangles: expected a 2-D grid, got shape {occ.shape}")
    rows, spans = _runs(occ)
    open_rects: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row of the rectangle growing down
    done: list[Rect] = []
    first = np.searchsorted(rows, np.arange(occ.shape[0] + 1)).tolist()
    span_list = spans.tolist()
    for r in range(occ.shape[0] + 1):
        here = {(s, e) for s, e in span_list[first[r] : first[r + 1]]} if r < occ.shape[0] else set()
        for key in [k for k in open_rects if k not in here]:
            done.append((open_rects.pop(key), key[0], r, key[1]))
        for key in here:
            open_rects.setdefault(key, r)
    return sorted(done, key=lambda t: (t[0], t[1]))


def boundary_segments(occupied: npt.NDArray[np.bool_]) -> list[CellSegment]:
    """The boundary between occupied and free cells, as maximal collinear segments in cell
    units (x = column, y = H - row), each directed with the free side on its left.

    Sides on the image's border are left out: there the map's bounds are the walls. A
    horizontal line y = H - k (k = 1..H-1, between rows k-1 above and k below) holds a
    westward run where the upper cell is occupied and the lower free, an eastward run where
    it is the reverse; vertical lines x = k likewise (southward: occupied on the west)."""
    occ = np.asarray(occupied, dtype=bool)
    h = occ.shape[0]
    out: list[CellSegment] = []
    above, below = occ[:-1, :], occ[1:, :]
    for mask, west in ((above & ~below, True), (~above & below, False)):
        rows, spans = _runs(mask)
        for k, (c0, c1) in zip((rows + 1).tolist(), spans.tolist()):
            y = float(h - k)
            out.append((float(c1), y, float(c0), y) if west else (float(c0), y, float(c1), y))
    left, right = occ[:, :-1].T, occ[:, 1:].T  # row i of these: the vertical line x = i + 1
    for mask, south in ((left & ~right, True), (~left & right, False)):
        cols, spans = _runs(mask)
        for k, (r0, r1) in zip((cols + 1).tolist(), spans.tolist()):
            top, bottom = float(h - r0), float(h - r1)
            out.append((float(k), top, float(k), bottom) if south else (float(k), bottom, float(k), top))
    return out
