"""Arc motion is exact, and collision triggers exactly at contact without tunnelling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenaug.actors.world.robot import arc_pose, first_contact
from scenaug.common.frames import wrap_angle
from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.spec import parse_map

CFG = EnvConfig()
WALL_X = 2.0
THIN = 0.01


def wall_world(thickness: float = THIN) -> World:
    """A room with a thin wall at x in [WALL_X, WALL_X + thickness] across its whole height."""
    spec = parse_map(
        {"name": "wall", "bounds": [-3, -3, 6, 3],
         "obstacles": [{"type": "rect", "center": [WALL_X + thickness / 2, 0], "size": [thickness, 6.0]}]},
        "<wall>",
    )
    return World(spec, CFG)


@settings(max_examples=40, deadline=None)
@given(
    v=st.floats(0.01, 0.5), w=st.floats(-math.pi / 2, math.pi / 2), t=st.floats(0.0, 0.2),
    yaw=st.floats(-math.pi, math.pi),
)
def test_arc_is_the_exact_constant_velocity_solution(v: float, w: float, t: float, yaw: float) -> None:
    # Fine Euler integration of x' = v cos th, y' = v sin th, th' = w converges to the arc.
    n = 4000
    x, y, th = 0.3, -0.2, yaw
    dt = t / n
    for _ in range(n):
        th_mid = th + 0.5 * w * dt
        x += v * math.cos(th_mid) * dt
        y += v * math.sin(th_mid) * dt
        th += w * dt
    ax, ay, ath = arc_pose((0.3, -0.2, yaw), v, w, t)
    assert ax == pytest.approx(x, abs=1e-9) and ay == pytest.approx(y, abs=1e-9)
    assert abs(wrap_angle(ath - th)) < 1e-9


def test_wrap_angle_range() -> None:
    for a in (-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 0.0, 7.0):
        wa = wrap_angle(a)
        assert -math.pi < wa <= math.pi
        assert math.isclose(math.cos(wa), math.cos(a), abs_tol=1e-12)


@settings(max_examples=60, deadline=None)
@given(rho=st.floats(1.0, 3.0), v=st.floats(0.02, 0.5), gap=st.sampled_from([-1e-6, 1e-6, -1e-3, 1e-3]))
def test_contact_triggers_exactly_at_contact_for_any_rho(rho: float, v: float, gap: float) -> None:
    world = wall_world()
    radius = CFG.robot_radius_m / rho
    v_s = v / rho
    travel = v_s * CFG.control_period_s
    # Place the robot so that the full step would end `gap` beyond contact distance.
    x0 = WALL_X - radius - travel - gap  # end clearance = radius + gap
    pose, collided = world.move((x0, 0.0, 0.0), v_s, 0.0, radius)
    assert collided == (gap < 0)
    if collided:
        # Stopped at contact: clearance equals the radius to within 1e-8 m.
        assert world.clearance(pose[0], pose[1]) == pytest.approx(radius, abs=1e-8)
    else:
        assert pose[0] == pytest.approx(x0 + travel, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(rho=st.floats(1.0, 100.0), w=st.floats(-math.pi / 2, math.pi / 2), offset=st.floats(0.0, 0.09))
def test_no_tunnelling_through_a_1cm_wall_at_max_speed(rho: float, w: float, offset: float) -> None:
    world = wall_world()
    radius = CFG.robot_radius_m / rho
    # Full imagined speed v_max, and also an exaggerated 10 m/s step of 2 m.
    for v in (CFG.v_max, 10.0):
        start = (WALL_X - radius - offset - 1e-4, 0.0, 0.0)
        end = arc_pose(start, v, w, CFG.control_period_s)
        if end[0] <= WALL_X - radius:
            continue  # this arc turns away before reaching the wall
        pose, collided = world.move(start, v, w, radius)
        assert collided, (rho, w, offset, v)
        assert pose[0] < WALL_X
        assert world.clearance(pose[0], pose[1]) == pytest.approx(radius, abs=1e-8)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 1000), rho=st.floats(1.0, 3.0),
    a0=st.floats(-1, 1), a1=st.floats(-1, 1),
)
def test_swept_check_agrees_with_dense_sampling(seed: int, rho: float, a0: float, a1: float) -> None:
    # In a cluttered map, a move is a collision iff some point of the arc is within r / rho,
    # and a collided move stops at the first such point.
    from scenaug.common.maps.catalog import load_map

    world = World(load_map("env2"), CFG)
    rng = np.random.default_rng(seed)
    radius = CFG.robot_radius_m / rho
    x, y = world.sample_free(rng, radius + 1e-3)
    start = (x, y, float(rng.uniform(-math.pi, math.pi)))
    v = (a0 + 1) / 2 * CFG.v_max / rho * 5  # 5x speed to make contacts common
    w = a1 * CFG.w_max
    pose, collided = world.move(start, v, w, radius)
    ts = np.linspace(0.0, CFG.control_period_s, 2001)
    clear = np.array([world.clearance(*arc_pose(start, v, w, t)[:2]) for t in ts])
    if collided:
        t_hit = first_contact(world.clearance, start, v, w, CFG.control_period_s, radius)
        assert t_hit is not None
        np.testing.assert_allclose(pose, arc_pose(start, v, w, t_hit), atol=1e-12)
        assert np.all(clear[ts < t_hit] > radius - 1e-9)  # nothing touched earlier
        assert world.clearance(pose[0], pose[1]) == pytest.approx(radius, abs=1e-7)
    else:
        assert np.all(clear > radius - 1e-9)
        np.testing.assert_allclose(pose, arc_pose(start, v, w, CFG.control_period_s), atol=1e-12)


def test_turning_in_place_never_collides_when_clear() -> None:
    world = wall_world()
    pose, collided = world.move((WALL_X - 0.25, 0.0, 0.0), 0.0, math.pi / 2, 0.2)
    assert not collided and pose[:2] == (WALL_X - 0.25, 0.0)
    _, collided = world.move((WALL_X - 0.15, 0.0, 0.0), 0.0, math.pi / 2, 0.2)
    assert collided  # already touching
