"""A ROS map (YAML + image) written for a test: the one writer that the occupancy, import, CLI
and training tests share."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

MAP_SAVER_KEYS: dict[str, object] = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
"""What map_saver writes beside ``image``, ``resolution`` and ``origin`` (it omits ``mode``)."""


def write_ros_map(folder: Path, pixels: np.ndarray, name: str = "m", image_suffix: str = ".png", **yaml_keys: object) -> Path:
    """``folder/<name><image_suffix>`` from ``pixels`` ((H, W) or (H, W, C) uint8, row 0 the
    top; 0 occupied, 254 free) and ``folder/<name>.yaml`` beside it; the YAML's path. The YAML
    holds ``image``, ``resolution`` 0.05 and ``origin`` [0, 0, 0] unless ``yaml_keys`` says
    otherwise, then ``yaml_keys`` as written (a test may pass a bad value, or a string)."""
    folder.mkdir(parents=True, exist_ok=True)
    image = f"{name}{image_suffix}"
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(folder / image)
    keys: dict[str, object] = {"image": image, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], **yaml_keys}
    path = folder / f"{name}.yaml"
    path.write_text("".join(f"{key}: {value}\n" for key, value in keys.items()))
    return path
