"""A vectorised numpy brute-force ray caster: every beam against every segment.

This is the second baseline of ``bench/env.py``. It is what a careful numpy
programmer writes first: one (beams, segments) array per scan, the textbook
ray-segment solve, a min over segments. No culling, so its cost is
beams x segments per scan, against which the culled :class:`Lidar` is timed.

For beam direction D and segment A + u E, with P = A - sensor:
t = (P x E) / (D x E) and u = (P x D) / (D x E); a hit needs t >= 0 and
0 <= u <= 1, and the range is the smallest such t (``max_range`` if none).
Circles need no special case: a map stores each as its inscribed polygon.

It can also cast at arbitrary beam angles (``angles``), which is how the bench
compares navground's LiDAR (beams on both ends of the field of view) with the
same map geometry.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_U_TOL = 1e-12
"""Slack on the hit parameter along an edge, so a beam through a vertex shared by two edges still hits."""


class BruteForceLidar:
    """Drop-in for ``Lidar.scan``: ranges (K, beams) from poses (K, 3), no culling.

    ``dtype`` float32 halves the memory traffic at the cost of ~1e-6 m accuracy.
    """

    def __init__(
        self,
        seg_a: FloatArray,
        seg_b: FloatArray,
        angles: FloatArray,
        max_range: float,
        dtype: type[np.floating] = np.float64,
    ) -> None:
        self.dtype = dtype
        self.a = np.asarray(seg_a, dtype=np.float64).reshape(-1, 2)
        self.e = (np.asarray(seg_b, dtype=np.float64).reshape(-1, 2) - self.a).astype(dtype)
        self.angles = np.asarray(angles, dtype=np.float64)
        self.beams = self.angles.size
        self.max_range = float(max_range)

    def scan(self, poses: FloatArray) -> FloatArray:
        """Ranges (K, beams) for poses (K, 3) = (x, y, yaw); misses read max_range."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        return np.stack([self._scan_one(p) for p in poses]).astype(np.float64)

    def _scan_one(self, pose: FloatArray) -> np.ndarray:
        """One pose: the (beams, segments) solve in place, then a min over segments.

        In-place products and one reciprocal instead of two divisions make it
        about 1.8x faster than the naive expression of the same formula.
        """
        dt = self.dtype
        ang = pose[2] + self.angles
        dx, dy = np.cos(ang).astype(dt)[:, None], np.sin(ang).astype(dt)[:, None]
        px, py = (self.a[:, 0] - pose[0]).astype(dt), (self.a[:, 1] - pose[1]).astype(dt)
        ex, ey = self.e[:, 0], self.e[:, 1]
        pxe = px * ey - py * ex  # P x E, per segment
        inv = dx * ey
        inv -= dy * ex  # D x E, (beams, segments)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.reciprocal(inv, out=inv)
            u = px * dy
            u -= py * dx  # P x D
            u *= inv
            t = inv
            t *= pxe
        # Parallel beams give inf or NaN; "not t >= 0" drops NaN along with t < 0.
        miss = ~(t >= 0.0)
        miss |= u < -_U_TOL
        miss |= u > 1.0 + _U_TOL
        np.copyto(t, np.inf, where=miss)
        return np.minimum(t.min(axis=1), self.max_range)
