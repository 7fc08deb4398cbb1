"""Top-down frames of one robot's episode, drawn with numpy and PIL (no display, no pymunk).

What a frame shows is the *real* (simulated) world, the one the env steps: the
map's walls and obstacles, the robot disc at its simulated radius r / rho with
its heading, the LiDAR rays and returns of that robot's real scan, the goal
with the real disc inside which the imagined distance counts as reached
(tolerance / rho), and the path so far. The policy sees this scene rho times
larger (Eq. 10); a caption above the map says so whenever rho != 1.

    canvas = MapCanvas(spec)                       # the map is drawn once
    frame = canvas.draw(scene_of(env))             # (H, W, 3) uint8, H and W multiples of 16

``NavEnv(render_mode="rgb_array").render()`` returns exactly this frame, so
gymnasium's ``RecordVideo`` can write it; both sides are multiples of 16, the
macroblock size that video encoders (ffmpeg's yuv420p) need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from PIL import Image, ImageDraw, ImageFont

from scenaug.actors.world.robot import Pose
from scenaug.common.maps.spec import MapSpec

Frame = npt.NDArray[np.uint8]
"""An RGB image (H, W, 3)."""
Points = npt.NDArray[np.float64]
"""World points (N, 2) in metres."""

BLOCK_PX = 16
"""Frame sides are multiples of this (video macroblocks)."""
CAPTION_PX = 32
"""Height of the two caption lines above the map."""
MARGIN_PX = 4
"""Blank border around the map, so that its walls fall inside the frame."""
FONT_PX = 12
RAY_EVERY = 12
"""Draw one LiDAR ray in this many beams (all returns are drawn as points)."""

BACKGROUND = (255, 255, 255)
CAPTION_BG = (235, 235, 235)
TEXT = (20, 20, 20)
WALL = (40, 40, 40)
OBSTACLE = (120, 120, 120)
RAY = (255, 190, 190)
HIT = (220, 30, 30)
ROBOT = (30, 90, 200)
HEADING = (250, 210, 40)
GOAL = (20, 160, 60)
TRAIL = (140, 170, 230)


@dataclass(frozen=True)
class Scene:
    """What one frame shows; every length is in the real map, in metres."""

    pose: Pose
    radius_m: float
    """The simulated robot radius r / rho."""
    goal: tuple[float, float]
    goal_radius_m: float
    """Real distance below which the goal counts as reached: tolerance / rho."""
    ranges: npt.NDArray[np.float64]
    """The raw real scan (beams,), as the simulated robot reads it."""
    beam_angles: npt.NDArray[np.float64]
    """Each beam's angle relative to the heading (beams,), radians."""
    max_range_m: float
    """Ranges at or beyond this are drawn as rays without a return."""
    rho: float
    steps: int
    max_steps: int
    outcome: str
    trail: Points = field(default_factory=lambda: np.zeros((0, 2)))
    """The robot's centre at each step so far (T, 2)."""


def caption(map_name: str, scene: Scene) -> tuple[str, str]:
    """The two caption lines: progress, then what augmentation does to this episode."""
    top = f"{map_name}   step {scene.steps}/{scene.max_steps}   {scene.outcome}"
    if scene.rho == 1.0:
        return top, f"rho = 1 (no augmentation): robot radius {scene.radius_m:.3f} m"
    return top, (
        f"rho = {scene.rho:.2f}: robot radius {scene.radius_m:.3f} m here; "
        f"the policy sees a world {scene.rho:.2f}x larger"
    )


def hit_points(scene: Scene) -> tuple[Points, Points]:
    """(ends, hits): every beam's end point (its return or its max range) and the returns alone."""
    x, y, yaw = scene.pose
    reach = np.minimum(scene.ranges, scene.max_range_m)
    angles = yaw + scene.beam_angles
    ends = np.stack([x + reach * np.cos(angles), y + reach * np.sin(angles)], axis=1)
    return ends, ends[scene.ranges < scene.max_range_m]


class MapCanvas:
    """Pixel geometry of one map (metres to pixels, y up) and its frames.

    The walls and obstacles are drawn once into a background that every frame copies.
    """

    def __init__(self, spec: MapSpec, map_width_px: int = 480) -> None:
        if map_width_px < BLOCK_PX:
            raise ValueError(f"map_width_px must be >= {BLOCK_PX}, got {map_width_px}")
        self.spec = spec
        width_m, height_m = spec.size
        self.px_per_m = map_width_px / width_m
        self.width = _round_up(map_width_px + 2 * MARGIN_PX, BLOCK_PX)
        self.height = _round_up(CAPTION_PX + math.ceil(height_m * self.px_per_m) + 2 * MARGIN_PX, BLOCK_PX)
        self.font = _font()
        self.background = self._draw_map()

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.height, self.width, 3

    def to_px(self, points: Points) -> Points:
        """World points (N, 2) to pixel coordinates (N, 2): x right, y down, below the caption."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        xmin, _, _, ymax = self.spec.bounds
        px = MARGIN_PX + (pts[:, 0] - xmin) * self.px_per_m
        py = CAPTION_PX + MARGIN_PX + (ymax - pts[:, 1]) * self.px_per_m
        return np.stack([px, py], axis=1)

    def draw(self, scene: Scene | None) -> Frame:
        """One frame; with no scene (before the first reset) the map alone."""
        image = self.background.copy()
        if scene is None:
            return np.asarray(image, dtype=np.uint8)
        ends, hits = hit_points(scene)
        draw = ImageDraw.Draw(image)
        self._draw_caption(draw, scene)
        self._draw_rays(draw, scene.pose, ends[::RAY_EVERY])
        self._draw_goal(draw, scene)
        self._draw_trail(draw, scene.trail)
        self._draw_robot(draw, scene)
        frame = np.array(image, dtype=np.uint8)
        self._stamp(frame, hits, HIT)  # ~1000 returns: numpy, ~40x faster than PIL shapes
        return frame

    # ---------------------------------------------------------------- layers

    def _draw_map(self) -> Image.Image:
        image = Image.new("RGB", (self.width, self.height), BACKGROUND)
        draw = ImageDraw.Draw(image)
        draw.rectangle((0, 0, self.width, CAPTION_PX - 1), fill=CAPTION_BG)
        for poly in self.spec.obstacles:
            draw.polygon(_xy_list(self.to_px(np.array(poly))), fill=OBSTACLE)
        xmin, ymin, xmax, ymax = self.spec.bounds
        corners = self.to_px(np.array([(xmin, ymax), (xmax, ymin)]))
        draw.rectangle(_box(corners[0], corners[1]), outline=WALL, width=2)
        return image

    def _draw_caption(self, draw: ImageDraw.ImageDraw, scene: Scene) -> None:
        for row, line in enumerate(caption(self.spec.name, scene)):
            draw.text((4, 3 + 14 * row), line, fill=TEXT, font=self.font)

    def _draw_rays(self, draw: ImageDraw.ImageDraw, pose: Pose, ends: Points) -> None:
        ox, oy = self.to_px(np.array(pose[:2]))[0]
        for ex, ey in self.to_px(ends):
            draw.line([(ox, oy), (ex, ey)], fill=RAY, width=1)

    def _draw_goal(self, draw: ImageDraw.ImageDraw, scene: Scene) -> None:
        self._draw_disc(draw, scene.goal, scene.goal_radius_m, outline=GOAL, width=2)
        gx, gy = self.to_px(np.array(scene.goal))[0]
        draw.ellipse((gx - 3, gy - 3, gx + 3, gy + 3), fill=GOAL)  # visible however small the disc

    def _stamp(self, frame: Frame, points: Points, colour: tuple[int, int, int]) -> None:
        """Paint a 3 x 3 pixel square at each world point (clipped to the frame)."""
        px = np.rint(self.to_px(points)).astype(np.int64)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                cols = np.clip(px[:, 0] + dx, 0, self.width - 1)
                rows = np.clip(px[:, 1] + dy, 0, self.height - 1)
                frame[rows, cols] = colour

    def _draw_trail(self, draw: ImageDraw.ImageDraw, trail: Points) -> None:
        if len(trail) > 1:
            draw.line(_xy_list(self.to_px(trail)), fill=TRAIL, width=2)

    def _draw_robot(self, draw: ImageDraw.ImageDraw, scene: Scene) -> None:
        x, y, yaw = scene.pose
        self._draw_disc(draw, (x, y), scene.radius_m, fill=ROBOT)
        tip = (x + scene.radius_m * math.cos(yaw), y + scene.radius_m * math.sin(yaw))
        line = self.to_px(np.array([(x, y), tip]))
        draw.line(_xy_list(line), fill=HEADING, width=max(1, round(0.25 * scene.radius_m * self.px_per_m)))

    def _draw_disc(
        self,
        draw: ImageDraw.ImageDraw,
        center: tuple[float, float],
        radius_m: float,
        fill: tuple[int, int, int] | None = None,
        outline: tuple[int, int, int] | None = None,
        width: int = 1,
    ) -> None:
        cx, cy = self.to_px(np.array(center))[0]
        r = radius_m * self.px_per_m
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=fill, outline=outline, width=width)


def _font() -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """Pillow's bundled font at FONT_PX where FreeType is built in, else its bitmap font."""
    try:
        return ImageFont.load_default(size=FONT_PX)
    except ImportError:  # a Pillow without FreeType
        return ImageFont.load_default()


def _round_up(n: int, block: int) -> int:
    return -(-n // block) * block


def _xy_list(px: Points) -> list[tuple[float, float]]:
    return [(float(a), float(b)) for a, b in px]


def _box(a: Points, b: Points) -> tuple[float, float, float, float]:
    """PIL's (x0, y0, x1, y1) with x0 <= x1 and y0 <= y1."""
    return float(min(a[0], b[0])), float(min(a[1], b[1])), float(max(a[0], b[0])), float(max(a[1], b[1]))
