"""Any robot's LaserScan pooled into the policy's training sectors, by angle.

Training pools a 1080-beam, 270° scan into 30 sectors by the minimum
(``actors/world/lidar.py``): beam j points at alpha_j = -fov/2 + (j + 1/2) fov/N
and sector k holds beams [k N/30, (k+1) N/30). A real LiDAR has its own beam
count, start angle and field of view, so here each real beam i, at

    theta_i = wrap(angle_min + i * angle_increment),

goes to the sector k = floor((theta_i + fov/2) / (fov/30)) that contains its
direction, and beams outside the trained field of view are ignored. For the
training geometry itself this puts beam j in sector j // 36 exactly, so the
drive node sees what the env saw (tested against the env's own observation).

A return counts as "no return" (read as ``no_return_m``, 5 m in training)
when it is NaN or inf, below the message's ``range_min`` or above its
``range_max`` (REP 117: such values are to be discarded), or beyond the
trained range clip; a hit within the clip reads its range, as in training.

    pooler = SectorPooler(TrainedLidar(270.0, 1080, 30, 5.0, 5.0))
    sectors = pooler.pool(scan)     # (30,) float32; ScanGeometryError if the FOV is not covered
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import ScenaugError
from scenaug.deploy.robot.cdr import Scan

_COVER_STEP_RAD = math.radians(0.05)
"""Spacing of the directions checked for coverage of the trained field of view."""
_EDGE_TOL = 1e-4
"""Angular slack (rad) at the field of view's edges: float32 angles in a LaserScan."""


class ScanGeometryError(ScenaugError):
    """A scan whose beams cannot fill the trained sectors (too narrow, or too sparse)."""


@dataclass(frozen=True)
class TrainedLidar:
    """The LiDAR geometry a policy was trained with (stored in the ONNX metadata)."""

    fov_deg: float
    beams: int
    sectors: int
    range_m: float
    """The range clip: hits beyond it read as no return."""
    no_return_m: float
    """What a missing return reads (equals range_m unless configured otherwise)."""

    @property
    def fov_rad(self) -> float:
        return math.radians(self.fov_deg)


def wrap(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Angles in [-pi, pi)."""
    return np.mod(a + math.pi, 2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class _Mapping:
    sector_of_beam: npt.NDArray[np.intp]
    """Sector index of each beam, -1 outside the trained field of view."""


class SectorPooler:
    """Pools scans into the trained sectors; the beam-to-sector map is built once per scan geometry."""

    def __init__(self, lidar: TrainedLidar) -> None:
        self.lidar = lidar
        self._cache: dict[tuple[float, float, int], _Mapping] = {}

    def pool(self, scan: Scan) -> npt.NDArray[np.float32]:
        """The (sectors,) min-pooled ranges of ``scan``; ScanGeometryError names a geometry that cannot work."""
        mapping = self.mapping(scan.angle_min, scan.angle_increment, int(scan.ranges.size))
        r = np.asarray(scan.ranges, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r <= self.lidar.range_m)
        cleaned = np.where(valid, r, self.lidar.no_return_m)
        inside = mapping.sector_of_beam >= 0
        out = np.full(self.lidar.sectors, np.inf)
        np.minimum.at(out, mapping.sector_of_beam[inside], cleaned[inside])
        return out.astype(np.float32)

    def mapping(self, angle_min: float, angle_increment: float, n: int) -> _Mapping:
        key = (float(angle_min), float(angle_increment), n)
        if key not in self._cache:
            self._cache[key] = self._build(*key)
        return self._cache[key]

    def _build(self, angle_min: float, inc: float, n: int) -> _Mapping:
        half = 0.5 * self.lidar.fov_rad
        if n < 1 or not (math.isfinite(angle_min) and math.isfinite(inc)) or inc == 0.0:
            raise ScanGeometryError(f"scan has {n} beams and angle_increment {inc}: not a usable scan")
        if inc < 0.0:  # a scan that turns clockwise: read it from its last beam
            raise ScanGeometryError(
                f"scan angle_increment {inc:.6f} < 0 (clockwise); only counter-clockwise scans (REP 103) are supported"
            )
        self._check_coverage(angle_min, inc, n)
        theta = wrap(angle_min + inc * np.arange(n, dtype=np.float64))
        width = self.lidar.fov_rad / self.lidar.sectors
        k = np.floor((theta + half) / width).astype(np.intp)
        k[(theta < -half - _EDGE_TOL) | (theta > half + _EDGE_TOL)] = -1
        k = np.where(k >= 0, np.clip(k, 0, self.lidar.sectors - 1), -1)
        counts = np.bincount(k[k >= 0], minlength=self.lidar.sectors)
        if (counts == 0).any():
            raise ScanGeometryError(
                f"scan of {n} beams every {math.degrees(inc):.3f} deg leaves sector {int(np.argmin(counts))} "
                f"of {self.lidar.sectors} empty: too sparse for the trained {self.lidar.fov_deg:g} deg sectors"
            )
        return _Mapping(k)

    def _check_coverage(self, angle_min: float, inc: float, n: int) -> None:
        """Every direction of the trained field of view lies within half a beam spacing of a beam."""
        half = 0.5 * self.lidar.fov_rad - _EDGE_TOL
        phi = np.arange(-half, half + _COVER_STEP_RAD, _COVER_STEP_RAD).clip(max=half)
        rel = np.mod(phi - angle_min, 2.0 * math.pi)  # in [0, 2 pi)
        covered = np.zeros(phi.shape, dtype=bool)
        for offset in (0.0, -2.0 * math.pi):  # a beam just after angle_min - 2 pi, too
            idx = np.rint((rel + offset) / inc)
            covered |= (idx >= 0) & (idx <= n - 1) & (np.abs(rel + offset - idx * inc) <= 0.5 * inc + _EDGE_TOL)
        if not covered.all():
            first = math.degrees(angle_min)
            last = math.degrees(angle_min + (n - 1) * inc)
            gap = math.degrees(float(phi[~covered][0]))
            raise ScanGeometryError(
                f"scan covers {first:.1f} to {last:.1f} deg ({n} beams), which does not cover the trained "
                f"{self.lidar.fov_deg:g} deg field of view ({-self.lidar.fov_deg / 2:g} to {self.lidar.fov_deg / 2:g} deg; "
                f"first gap at {gap:.1f} deg)"
            )
