"""A vectorised, exact 2-D LiDAR over a fixed set of line segments.

Each beam j of a scan from pose (x, y, yaw) points at yaw + alpha_j with
alpha_j = -fov/2 + (j + 1/2) * fov/N, so the beams are symmetric about the
heading. A beam's range is the distance to the first segment it hits, or
``max_range`` for a missing return (the authors' clip reads a miss as 5 m).

Why not ray-cast in pymunk: ``segment_query_first`` costs about 3 us per beam
(3 ms per 1080-beam scan). Solving every beam against every segment in numpy
still costs ~0.5 ms. What makes the scan cheap is culling, done once per scan
for all segments at once:

1. back faces: the world lists edges with free space on their left, and a
   beam from free space always enters a convex obstacle (or meets a wall)
   through an edge whose left side holds the sensor;
2. range: edges farther than ``max_range`` cannot return;
3. angle: each remaining edge subtends an interval of directions, and only
   the beams inside it are solved (ragged beam ranges built with
   ``np.repeat``), so the work is about the sum of the visible angular widths
   rather than beams x segments.

The intersections are exact in float64 (no sampling), and agree with pymunk's
``segment_query_first`` to ~1e-12 m; ``reference_scan`` is that per-beam
pymunk baseline, kept for tests and the benchmark.

    >>> import numpy as np
    >>> a = np.array([[1.0, -1.0]]); b = np.array([[1.0, 1.0]])   # wall at x = 1
    >>> lidar = Lidar(a, b, beams=4, fov_rad=np.pi / 2, max_range=5.0)
    >>> lidar.scan(np.array([[0.0, 0.0, 0.0]])).round(3)
    array([[1.203, 1.02 , 1.02 , 1.203]])
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scenaug.common.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

_ANGLE_PAD = 1e-9
"""Directions padding for the angular cull; the exact solve decides the edge beams."""
_U_TOL = 1e-12
"""Hit parameter tolerance along an edge, so a beam through a shared vertex is not lost."""


class Lidar:
    """Exact ray casting of ``beams`` beams against segments A[i] -> B[i].

    Call sequence::

        lidar = Lidar(seg_a, seg_b, beams=1080, fov_rad=1.5 * np.pi, max_range=5.0)
        ranges = lidar.scan(poses)          # poses (K, 3) -> ranges (K, beams)
        pooled = pool_min(ranges, 36)       # (K, beams // 36)

    ``one_sided`` (the default) culls edges whose left side does not hold the
    sensor; it is exact when every edge has free space on its left and the
    sensor is in free space, which the world guarantees.
    """

    def __init__(
        self,
        seg_a: FloatArray,
        seg_b: FloatArray,
        beams: int,
        fov_rad: float,
        max_range: float,
        one_sided: bool = True,
        no_return: float | None = None,
    ) -> None:
        self.a = np.ascontiguousarray(seg_a, dtype=np.float64).reshape(-1, 2)
        self.b = np.ascontiguousarray(seg_b, dtype=np.float64).reshape(-1, 2)
        if self.a.shape != self.b.shape:
            raise ValueError("segment endpoint arrays must have the same shape")
        self.e = self.b - self.a
        self.e_len2 = np.einsum("ij,ij->i", self.e, self.e)
        self.beams = int(beams)
        self.fov_rad = float(fov_rad)
        self.max_range = float(max_range)
        self.no_return = self.max_range if no_return is None else float(no_return)
        """What a beam with no hit within max_range reads (the authors' code: 5 m, whatever the range)."""
        self.one_sided = one_sided
        self.step_rad = self.fov_rad / self.beams
        self.alpha0 = -0.5 * self.fov_rad + 0.5 * self.step_rad
        self.angles = self.alpha0 + self.step_rad * np.arange(self.beams)
        turn = 2.0 * math.pi / self.step_rad
        if abs(turn - round(turn)) > 1e-6:
            raise ConfigError(
                f"env.lidar_beams: the beam spacing must divide a full turn "
                f"(360 deg / spacing = {turn:.4f}, not an integer)"
            )
        # Slot s points at alpha0 + s * step; slots >= beams lie outside the FOV.
        self.n_slots = max(int(round(turn)), self.beams)
        slot_angles = self.alpha0 + self.step_rad * np.arange(self.n_slots)
        self.cos_s = np.cos(slot_angles)
        self.sin_s = np.sin(slot_angles)
        # Culling constants: |e| * range for the line distance, boxes grown by range.
        self.range_len = self.max_range * np.sqrt(self.e_len2)
        self.box_lo = np.minimum(self.a, self.b) - self.max_range
        self.box_hi = np.maximum(self.a, self.b) + self.max_range

    def scan(self, poses: FloatArray) -> FloatArray:
        """Ranges (K, beams) from poses (K, 3) = (x, y, yaw); misses read ``no_return``."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        k_count = poses.shape[0]
        n_slots = self.n_slots
        out = np.full(k_count * n_slots, np.inf)
        if self.a.shape[0] == 0:
            return self._ranges(out, k_count)

        # 1. Cull per (pose, segment) on (K, M) arrays: back faces, lines and boxes out of range.
        x, y = poses[:, 0:1], poses[:, 1:2]
        px = self.a[:, 0] - x
        py = self.a[:, 1] - y
        ex, ey = self.e[:, 0], self.e[:, 1]
        cross = ey * px - ex * py  # |e| * signed distance of the sensor to the line
        if self.one_sided:
            keep = (cross > 0.0) & (cross < self.range_len)
        else:
            keep = (cross != 0.0) & (np.abs(cross) < self.range_len)
        keep &= (x > self.box_lo[:, 0]) & (x < self.box_hi[:, 0])
        keep &= (y > self.box_lo[:, 1]) & (y < self.box_hi[:, 1])
        ks, ms = np.nonzero(keep)
        if ks.size == 0:
            return self._ranges(out, k_count)

        # 2. Survivors in each sensor's frame; the beam directions are then fixed.
        yaw = poses[ks, 2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        px, py, ex, ey, cross = px[ks, ms], py[ks, ms], ex[ms], ey[ms], cross[ks, ms]
        px, py = cy * px + sy * py, cy * py - sy * px
        ex, ey = cy * ex + sy * ey, cy * ey - sy * ex
        if not self.one_sided:  # orient every edge counter-clockwise about the sensor
            flip = cross < 0.0
            px, py = np.where(flip, px + ex, px), np.where(flip, py + ey, py)
            ex, ey, cross = np.where(flip, -ex, ex), np.where(flip, -ey, ey), np.abs(cross)
        qx, qy = px + ex, py + ey
        width = np.arctan2(cross, px * qx + py * qy)

        # 3. Beam slots inside each edge's angular interval (ragged); slot s points at
        # alpha0 + s * step, and slots past the field of view are written, then dropped.
        rel = np.arctan2(py, px) - self.alpha0
        lo = np.ceil((rel - _ANGLE_PAD) / self.step_rad).astype(np.int64)
        hi = np.floor((rel + width + _ANGLE_PAD) / self.step_rad).astype(np.int64)
        cnt = np.maximum(hi - lo + 1, 0)
        total = int(cnt.sum())
        if total == 0:
            return self._ranges(out, k_count)
        pair = np.repeat(np.arange(ks.size), cnt)
        slot = np.arange(total) + np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
        slot %= n_slots

        # 4. Exact ray-segment solve: P + u E = t D with D = (cos, sin)(alpha).
        ca, sa = self.cos_s[slot], self.sin_s[slot]
        ex_p, ey_p = ex[pair], ey[pair]
        denom = np.maximum(ca * ey_p - sa * ex_p, 1e-300)  # > 0 for a beam that can hit
        c = px[pair] * sa - py[pair] * ca  # u * denom
        t = cross[pair] / denom
        t[(c < -_U_TOL * denom) | (c > (1.0 + _U_TOL) * denom)] = np.inf
        np.minimum.at(out, ks[pair] * n_slots + slot, t)
        return self._ranges(out, k_count)

    def _ranges(self, nearest: FloatArray, k_count: int) -> FloatArray:
        """Nearest hits per slot, beyond-range ones read ``no_return``; the beams of each pose."""
        nearest[nearest > self.max_range] = self.no_return
        return nearest.reshape(k_count, self.n_slots)[:, : self.beams].copy()


def pool_min(ranges: FloatArray, window: int) -> FloatArray:
    """Min over consecutive windows of ``window`` beams: (..., N) -> (..., N // window)."""
    arr = np.asarray(ranges)
    n = arr.shape[-1]
    if window <= 0 or n % window:
        raise ValueError(f"window {window} must divide the beam count {n}")
    return arr.reshape(*arr.shape[:-1], n // window, window).min(axis=-1)


def reference_scan(space: object, pose: FloatArray, lidar: Lidar) -> FloatArray:
    """The per-beam pymunk baseline: one ``segment_query_first`` per beam.

    Slow (about 3 us per beam); used as ground truth in tests and as the
    benchmark's baseline. ``space`` is a ``pymunk.Space`` holding the world.
    """
    import pymunk  # local: lidar math itself needs no physics engine

    assert isinstance(space, pymunk.Space)
    x, y, yaw = (float(v) for v in pose)
    r = lidar.max_range
    flt = pymunk.ShapeFilter()
    out = np.full(lidar.beams, r)
    for j, alpha in enumerate(lidar.angles):
        ang = yaw + float(alpha)
        end = (x + r * math.cos(ang), y + r * math.sin(ang))
        info = space.segment_query_first((x, y), end, 0.0, flt)
        if info is not None:
            out[j] = info.alpha * r
    return out
