"""The window behind ``NavEnv(render_mode="human")``: pygame, optional and imported only here.

pygame is not a scenaug dependency (a training machine has no screen). Without
it, or without a display, opening the window raises at once with a line that
says what to do instead, rather than failing at the first frame::

    window = HumanWindow((width, height), fps=5.0, title="scenaug env1")
    window.show(frame)       # (H, W, 3) uint8, paced at fps
    window.close()           # idempotent
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

INSTEAD = "or use render_mode='rgb_array' (e.g. with gymnasium.wrappers.RecordVideo)"


class DisplayUnavailable(gymnasium.error.Error):
    """pygame is installed but cannot open a window (no display, or a bad SDL_VIDEODRIVER)."""


def _pygame() -> ModuleType:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout
    try:
        import pygame
    except ImportError as exc:
        raise gymnasium.error.DependencyNotInstalled(
            f"render_mode='human' needs pygame, which scenaug does not install: pip install pygame, {INSTEAD}"
        ) from exc
    return pygame


class HumanWindow:
    """One pygame window showing the env's frames at its control rate."""

    def __init__(self, size_wh: tuple[int, int], fps: float, title: str) -> None:
        self._pg: Any = _pygame()
        try:
            self._pg.display.init()
            self.screen = self._pg.display.set_mode(size_wh)
        except self._pg.error as exc:
            self._pg.display.quit()
            raise DisplayUnavailable(f"render_mode='human' cannot open a window ({exc}); {INSTEAD}") from exc
        self._pg.display.set_caption(title)
        self.fps = fps
        self.clock = self._pg.time.Clock()
        self.open = True

    def show(self, frame: npt.NDArray[np.uint8]) -> None:
        """Blit one frame and wait out the rest of the control period (real-time playback)."""
        if not self.open:
            return
        self._pg.event.pump()  # keeps the window responsive to the window manager
        surface = self._pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self.screen.blit(surface, (0, 0))
        self._pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        if self.open:
            self.open = False
            self._pg.display.quit()
