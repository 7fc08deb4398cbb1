"""A ROS map (YAML + image) written for a test, as map_saver writes one: the one helper the
import, CLI and training tests share."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image


def write_ros_map(
    folder: Path, pixels: np.ndarray, name: str, *, image_suffix: str = ".pgm", resolution: Any = 0.05,
    origin: tuple[float, float] = (0.0, 0.0), mode: str | None = None,
) -> Path:
    """``folder/<name><image_suffix>`` from ``pixels`` (0 occupied, 254 free) and ``folder/<name>.yaml``
    beside it with map_saver's thresholds; the YAML's path. ``resolution`` is written as given
    (a test may pass a bad one); ``mode`` only when given (map_saver omits it: trinary)."""
    folder.mkdir(parents=True, exist_ok=True)
    image = f"{name}{image_suffix}"
    Image.fromarray(pixels).save(folder / image)
    path = folder / f"{name}.yaml"
    lines = [f"image: {image}", f"resolution: {resolution}", f"origin: [{origin[0]}, {origin[1]}, 0.0]", "negate: 0",
             "occupied_thresh: 0.65", "free_thresh: 0.196", *([f"mode: {mode}"] if mode else [])]  # fmt: skip
    path.write_text("\n".join(lines) + "\n")
    return path
