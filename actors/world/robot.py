"""Differential-drive motion as exact circular arcs, and swept collision.

The paper follows DWA: (v, w) is held for one control period, so the centre
moves on a circular arc (a straight line when w = 0). ``arc_pose`` integrates
it in closed form in the chord form

    dtheta = w t,   chord = v t * sinc(dtheta / 2),
    x' = x + chord cos(theta + dtheta / 2),  y' = y + chord sin(theta + dtheta / 2),

which is exact for every w and has no 1/w blow-up near straight motion.

Collision is a property of the whole arc, not of its end point: a fast,
shrunken robot (radius r / rho) could otherwise step over a 1 cm wall.
``first_contact`` finds the first time at which the clearance (signed
distance from the centre to the nearest obstacle) drops to the radius. The
clearance along the path is |v|-Lipschitz in time, so an interval [ta, tb]
whose end clearances satisfy (d_a + d_b - |v| (tb - ta)) / 2 > r cannot
touch; other intervals are halved, earliest first. The result is the contact
time to within ``tol_m`` of travel, never late by more than that and never
missing a wall of any thickness.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from scenaug.common.frames import Pose, wrap_angle

Clearance = Callable[[float, float], float]
"""clearance(x, y): signed distance from (x, y) to the nearest obstacle."""

CONTACT_TOL_M = 1e-9
"""How far past the exact contact the reported contact point may be."""
_MIN_SPLIT_M = 1e-7
"""Intervals shorter than this with clear ends are accepted as clear (graze bound)."""


def arc_pose(pose: Pose, v: float, w: float, t: float) -> Pose:
    """Pose after moving for ``t`` seconds at constant (v, w) from ``pose``."""
    x, y, yaw = pose
    dth = w * t
    chord = v * t * float(np.sinc(dth / (2.0 * math.pi)))  # np.sinc(x) = sin(pi x)/(pi x)
    mid = yaw + 0.5 * dth
    return x + chord * math.cos(mid), y + chord * math.sin(mid), wrap_angle(yaw + dth)


def first_contact(
    clearance: Clearance,
    pose: Pose,
    v: float,
    w: float,
    duration: float,
    radius: float,
    d_start: float | None = None,
    tol_m: float = CONTACT_TOL_M,
) -> float | None:
    """Earliest t in [0, duration] with clearance(arc(t)) <= radius, or None.

    ``d_start`` is the clearance at ``pose`` if the caller already knows it.
    """
    speed = abs(v)
    d0 = clearance(pose[0], pose[1]) if d_start is None else d_start
    if d0 <= radius:
        return 0.0
    if speed * duration == 0.0 or d0 - speed * duration > radius:
        return None  # cannot travel far enough to touch anything

    def at(t: float) -> float:
        x, y, _ = arc_pose(pose, v, w, t)
        return clearance(x, y)

    t_tol = tol_m / speed
    t_min = _MIN_SPLIT_M / speed
    # Depth-first over time intervals, earliest first: the first interval whose
    # end is in contact, after all earlier ones were proven clear, brackets the
    # first contact; it is then bisected down to t_tol.
    stack: list[tuple[float, float, float, float]] = [(0.0, d0, duration, at(duration))]
    while stack:
        ta, da, tb, db = stack.pop()
        if db > radius:
            if 0.5 * (da + db - speed * (tb - ta)) > radius or tb - ta < t_min:
                continue
            tm = 0.5 * (ta + tb)
            dm = at(tm)
            stack.append((tm, dm, tb, db))  # later half is examined second
            stack.append((ta, da, tm, dm))
            continue
        # Contact at tb and none before ta: bisect for the crossing, keeping any
        # earlier dip that the Lipschitz bound cannot exclude.
        while tb - ta > t_tol:
            tm = 0.5 * (ta + tb)
            dm = at(tm)
            if dm <= radius:
                tb = tm
            elif 0.5 * (da + dm - speed * (tm - ta)) > radius or tm - ta < t_min:
                ta, da = tm, dm
            else:
                # An earlier graze is possible in [ta, tm]; search it first, the
                # bracket [tm, tb] stays as the fallback.
                stack.append((tm, dm, tb, db))
                stack.append((ta, da, tm, dm))
                break
        else:
            return tb
    return None
