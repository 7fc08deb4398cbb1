"""The drive node's live view: the real scan, the pooled sectors, the goal and the command.

Everything is in the robot frame (x forward, y left), one row per control
step on the ``drive_step`` timeline::

    view = DriveView.open(["spawn"], fov_deg=270.0, sectors=30)   # or ["save", DIR], ["connect", URL]
    view.step(angles, ranges, sectors, goal_xy, v, w, status)
    view.close()

Entity paths: ``drive/scan`` (every finite return), ``drive/sectors`` (each
sector's pooled range as an arc), ``drive/goal``, ``drive/cmd`` (an arrow of
length v along the heading turned by w), ``drive/cmd/v``, ``drive/cmd/w``
(scalars) and ``drive/log`` (stops and their reasons).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rerun as rr

from scenaug.common.config.sections import MonitorConfig
from scenaug.common.errors import ConfigError
from scenaug.common.monitor.sinks import SinkChoice, attach_sink

APP_ID = "scenaug"


class DriveView:
    """One rerun recording for one drive node."""

    def __init__(self, rec: rr.RecordingStream, sink: SinkChoice, fov_deg: float, sectors: int) -> None:
        self.rec, self.sink = rec, sink
        self.edges = np.linspace(-math.radians(fov_deg) / 2, math.radians(fov_deg) / 2, sectors + 1)
        self.steps = 0
        self._status = ""

    @classmethod
    def open(cls, spec: list[str], fov_deg: float, sectors: int) -> DriveView:
        """``spec``: ``spawn``, ``save DIR`` or ``connect URL`` (the --rerun words)."""
        kind, arg = spec[0], (spec[1] if len(spec) > 1 else "")
        if kind not in ("spawn", "save", "connect") or len(spec) > 2:
            raise ConfigError(f"--rerun {' '.join(spec)}: expected spawn, save DIR or connect URL")
        cfg = MonitorConfig(rerun=kind, rerun_url=arg if kind == "connect" else "")  # type: ignore[arg-type]
        rec = rr.RecordingStream(APP_ID, recording_id="drive")
        run_dir = Path(arg if kind == "save" and arg else ".")
        sink = attach_sink(rec, cfg, run_dir, "drive", "0", 9876, 9090, 1.0, 1.0)
        return cls(rec, sink, fov_deg, sectors)

    def step(self, angles: npt.NDArray[np.floating] | None, ranges: npt.NDArray[np.floating] | None,
             sectors: npt.NDArray[np.floating] | None, goal_xy: tuple[float, float] | None, v: float, w: float,
             status: str) -> None:
        rec = self.rec
        rec.set_time("drive_step", sequence=self.steps)
        self.steps += 1
        if angles is not None and ranges is not None:
            ok = np.isfinite(ranges)
            r, a = ranges[ok], angles[ok]
            rec.log("drive/scan", rr.Points2D(np.column_stack([r * np.cos(a), r * np.sin(a)]), radii=0.02))
        if sectors is not None:
            strips = []
            for k, rk in enumerate(sectors):
                arc = np.linspace(self.edges[k], self.edges[k + 1], 8)
                strips.append(np.column_stack([rk * np.cos(arc), rk * np.sin(arc)]))
            rec.log("drive/sectors", rr.LineStrips2D(strips, radii=0.03))
        if goal_xy is not None:
            rec.log("drive/goal", rr.Points2D([goal_xy], radii=0.1))
        rec.log("drive/cmd", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[[v * math.cos(w), v * math.sin(w)]]))
        rec.log("drive/cmd/v", rr.Scalars(float(v)))
        rec.log("drive/cmd/w", rr.Scalars(float(w)))
        if status != self._status:
            rec.log("drive/log", rr.TextLog(f"stop: {status}" if status else "driving"))
            self._status = status

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
