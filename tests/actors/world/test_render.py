"""NavEnv rendering: RecordVideo writes a real clip, frames show the real world
(map, robot at r / rho with its heading, the scan it reads, the goal, rho), and
"human" opens a pygame window or refuses with a line saying what to do instead."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import gymnasium
import imageio.v2 as imageio
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordVideo

import scenaug.actors  # noqa: F401 - registers scenaug/Nav-v0
from scenaug.actors.world import render
from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.render import BLOCK_PX, MapCanvas, caption
from scenaug.actors.world.viewer import DisplayUnavailable
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.catalog import BUILTIN_MAPS, load_map
from scenaug.common.maps.spec import Task

# In env1's open space: nothing within 1 m, the bottom wall 0.5 m ahead when facing down.
OPEN = Task("open", (6.0, 0.5), -math.pi / 2, (6.5, 2.0))
FORWARD = np.array([0.2, 0.0], dtype=np.float32)


def frame_at(task: Task, rho: float = 1.0, **env_kwargs: object) -> tuple[NavEnv, np.ndarray]:
    env = NavEnv(map="env1", augment=True, render_mode="rgb_array", **env_kwargs)  # type: ignore[arg-type]
    env.reset(seed=0, options={"task": task, "rho": rho})
    frame = env.render()
    assert frame is not None
    return env, frame


def pixel(env: NavEnv, frame: np.ndarray, xy: tuple[float, float]) -> tuple[int, ...]:
    px, py = np.rint(env.canvas.to_px(np.array(xy))[0]).astype(int)
    return tuple(int(c) for c in frame[py, px])


def test_record_video_writes_a_clip_with_every_frame(tmp_path: Path) -> None:
    env = gymnasium.make("scenaug/Nav-v0", map="env1", augment=True, render_mode="rgb_array")
    shape = env.unwrapped.render().shape  # type: ignore[union-attr]
    recorder = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda _: True, name_prefix="nav")
    recorder.reset(seed=0, options={"task": Task("far", (1.0, 0.55), 0.0, (7.0, 0.55)), "rho": 2.0})
    steps = 12
    for _ in range(steps):
        _, _, terminated, truncated, _ = recorder.step(FORWARD)
        assert not (terminated or truncated)
    recorder.close()
    (clip,) = (tmp_path / "videos").glob("nav-episode-0.mp4")
    reader = imageio.get_reader(clip, format="ffmpeg")
    try:
        assert reader.get_meta_data()["fps"] == pytest.approx(5.0)  # 1 / control period
        frames = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    assert len(frames) == steps + 1  # the reset frame and one per step
    assert frames[0].shape == shape
    assert not np.array_equal(frames[0], frames[-1])  # the robot moved


def test_check_env_passes_with_rendering_on() -> None:
    env = gymnasium.make("scenaug/Nav-v0", map="env2", augment=True, render_mode="rgb_array")
    check_env(env.unwrapped)  # render checks included


def test_render_fps_is_the_control_rate_and_modes_are_declared() -> None:
    assert NavEnv.metadata == {"render_modes": ["rgb_array", "human"], "render_fps": 5.0}
    fast = NavEnv(EnvConfig(control_period_s=0.1), render_mode="rgb_array")
    assert fast.metadata["render_fps"] == pytest.approx(10.0)
    assert NavEnv.metadata["render_fps"] == 5.0  # the instance has its own copy
    with pytest.raises(ValueError, match="render_mode must be None, 'rgb_array' or 'human', got 'rgb'"):
        NavEnv(render_mode="rgb")


@pytest.mark.parametrize("name", BUILTIN_MAPS)
def test_frames_fit_video_macroblocks_and_show_every_obstacle(name: str) -> None:
    spec = load_map(name)
    canvas = MapCanvas(spec)
    frame = canvas.draw(None)
    assert frame.shape == canvas.shape and frame.shape[0] % BLOCK_PX == 0 and frame.shape[1] % BLOCK_PX == 0
    for poly in spec.obstacles:
        cx, cy = np.rint(canvas.to_px(np.mean(poly, axis=0))[0]).astype(int)
        assert tuple(frame[cy, cx]) == render.OBSTACLE
    xmin, ymin, xmax, ymax = spec.bounds
    for corner in [(xmin, ymin), (xmax, ymax)]:
        cx, cy = np.rint(canvas.to_px(np.array(corner))[0]).astype(int)
        assert tuple(frame[cy, cx]) == render.WALL  # the walls are inside the frame


def robot_pixels(frame: np.ndarray) -> int:
    return int(np.sum(np.all(frame == render.ROBOT, axis=2) | np.all(frame == render.HEADING, axis=2)))


def test_robot_is_drawn_at_its_simulated_size_and_heading() -> None:
    env, full = frame_at(OPEN, rho=1.0)
    _, half = frame_at(OPEN, rho=2.0)
    r_px = env.env_cfg.robot_radius_m * env.canvas.px_per_m
    assert robot_pixels(full) == pytest.approx(math.pi * r_px**2, rel=0.15)
    assert robot_pixels(full) / robot_pixels(half) == pytest.approx(4.0, rel=0.25)  # r / rho
    x, y = OPEN.start_xy
    assert pixel(env, full, (x, y - 0.6 * 0.2)) == render.HEADING  # facing -y: down the image
    assert pixel(env, full, (x, y + 0.6 * 0.2)) == render.ROBOT
    left = Task("left", (6.0, 1.0), math.pi, (6.5, 2.0))
    env, frame = frame_at(left)
    assert pixel(env, frame, (6.0 - 0.12, 1.0)) == render.HEADING
    assert pixel(env, frame, (6.0 + 0.12, 1.0)) == render.ROBOT


def test_the_scan_drawn_is_the_one_the_simulated_robot_reads() -> None:
    env, frame = frame_at(OPEN, rho=2.0)
    assert pixel(env, frame, (6.0, 0.0)) == render.HIT  # the wall straight ahead
    scene = env.scene()
    assert scene is not None
    ends, hits = render.hit_points(scene)
    returns = env.last_scan < env.world.lidar.no_return
    assert len(hits) == int(returns.sum()) > 0
    np.testing.assert_allclose(np.hypot(*(ends - OPEN.start_xy).T), np.minimum(env.last_scan, 5.0))
    colours = [pixel(env, frame, (float(hx), float(hy))) for hx, hy in hits[::7]]
    assert sum(c == render.HIT for c in colours) >= 0.95 * len(colours)
    env.step(FORWARD)  # the drawing follows the robot
    moved = env.render()
    assert moved is not None and not np.array_equal(moved, frame)


def test_goal_and_rho_are_in_the_frame() -> None:
    env, plain = frame_at(OPEN, rho=1.0)
    _, augmented = frame_at(OPEN, rho=2.5)
    assert pixel(env, plain, OPEN.goal_xy) == render.GOAL
    scene = env.scene()
    assert scene is not None
    top, second = caption("env1", scene)
    assert top == "env1   step 0/200   running" and "rho = 1 (no augmentation)" in second
    env.reset(seed=0, options={"task": OPEN, "rho": 2.5})
    scene = env.scene()
    assert scene is not None
    assert "rho = 2.50: robot radius 0.080 m here; the policy sees a world 2.50x larger" in caption("env1", scene)[1]
    rows = slice(0, render.CAPTION_PX)
    assert np.any(augmented[rows] == render.TEXT[0])  # the caption is drawn...
    assert not np.array_equal(plain[rows], augmented[rows])  # ...and says which rho


def test_rgb_array_before_reset_is_the_map_and_no_mode_renders_nothing() -> None:
    env = NavEnv(map="env3", render_mode="rgb_array")
    np.testing.assert_array_equal(env.render(), MapCanvas(env.map_spec).draw(None))
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert NavEnv(map="env3").render() is None


def test_human_mode_shows_each_frame_in_a_pygame_window(monkeypatch: pytest.MonkeyPatch) -> None:
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a screen, as SDL's docs describe
    env = NavEnv(map="env1", render_mode="human")
    try:
        for act in (lambda: env.reset(seed=0, options={"task": OPEN}), lambda: env.step(FORWARD)):
            act()  # each draws the window by itself (gymnasium's "human" contract)
            shown = pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)
            np.testing.assert_array_equal(shown, env.canvas.draw(env.scene()))
        assert env.render() is None
    finally:
        env.close()
    assert not pygame.display.get_init()


def test_human_mode_without_a_display_refuses_clearly(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "no-such-driver")
    with pytest.raises(DisplayUnavailable, match=r"render_mode='human' cannot open a window .*or use render_mode='rgb_array'"):
        NavEnv(map="env1", render_mode="human")


def test_human_mode_without_pygame_says_how_to_get_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame now raises ImportError
    with pytest.raises(gymnasium.error.DependencyNotInstalled, match="needs pygame.*pip install pygame"):
        NavEnv(map="env1", render_mode="human")
