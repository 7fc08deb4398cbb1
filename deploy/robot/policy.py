"""The exported policy on a robot: onnxruntime and the ONNX file's metadata, no torch.

    policy = OnnxPolicy.load("policy.onnx")
    policy.info.lidar.fov_deg, policy.info.v_max       # what it was trained with
    action, (v, w) = policy.act(obs)                   # obs (34,) float32

The observation is clipped into the layout's limits before it goes in, as the
env's Eq. 10 clip does (``augment.imagined_observation`` with rho = 1): the
graph itself is the bare network, so that it matches the torch policy on any
input. The clip is ``augment.clip_observation`` on the :class:`ObsLayout` rebuilt
from the metadata, so the training's bounds, a goal-distance cap
(``env.goal_distance_cap_m``) included, are the robot's::

    policy.info.layout.goal_dist_cap                   # 0.0, or the cap the policy trained with
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from scenaug.common.augment import ObsLayout, clip_observation
from scenaug.common.errors import ScenaugError
from scenaug.deploy.robot.scan import TrainedLidar

FORMAT = "scenaug-onnx-policy/1"


class PolicyFileError(ScenaugError):
    """An ONNX file that is missing, unreadable, or not a scenaug policy."""


@dataclass(frozen=True)
class PolicyInfo:
    """What the ONNX metadata says about the policy and the world it was trained in."""

    lidar: TrainedLidar
    v_max: float
    w_max: float
    control_period_s: float
    goal_tolerance_m: float
    layout: ObsLayout
    """The training's observation layout: its bounds clip what the robot feeds the policy."""
    method: dict[str, str]
    policy_version: int
    scores: dict[str, object]

    @property
    def obs_dim(self) -> int:
        return self.layout.dim

    @property
    def goal_dist_index(self) -> int:
        return self.layout.goal_dist

    @property
    def lower(self) -> npt.NDArray[np.float32]:
        return self.layout.lower_limits()

    @property
    def upper(self) -> npt.NDArray[np.float32]:
        """What each entry is clipped at: the training limits, the goal-distance cap included."""
        return self.layout.observed_upper()


def _layout(obs: dict[str, Any], v_max: float, w_max: float) -> ObsLayout:
    """The layout the metadata describes; ValueError if its limits are not that layout's."""
    upper = np.asarray(obs["upper_limits"], dtype=np.float32)
    lower = np.asarray(obs["lower_limits"], dtype=np.float32)
    goal = int(obs["goal_dist"])
    cap = float(obs.get("goal_dist_cap", 0.0))  # absent: a file exported before the cap existed
    layout = ObsLayout(int(obs["sectors"]), float(upper[0]), float(upper[goal]), v_max, w_max, cap)
    if not (np.array_equal(layout.upper_limits(), upper) and np.array_equal(layout.lower_limits(), lower)):
        raise ValueError("observation limits are not those of a scenaug layout")
    return layout


def _info(props: dict[str, str], path: Path) -> PolicyInfo:
    if props.get("scenaug/format") != FORMAT:
        raise PolicyFileError(f"{path}: not a scenaug policy (metadata scenaug/format {props.get('scenaug/format')!r})")
    try:
        obs, lidar = json.loads(props["scenaug/observation"]), json.loads(props["scenaug/lidar"])
        v_max, w_max = float(props["scenaug/v_max"]), float(props["scenaug/w_max"])
        return PolicyInfo(
            lidar=TrainedLidar(float(lidar["fov_deg"]), int(lidar["beams"]), int(lidar["sectors"]),
                               float(lidar["range_m"]), float(lidar["no_return_m"])),
            v_max=v_max,
            w_max=w_max,
            control_period_s=float(props["scenaug/control_period_s"]),
            goal_tolerance_m=float(props["scenaug/goal_tolerance_m"]),
            layout=_layout(obs, v_max, w_max),
            method=json.loads(props["scenaug/method"]),
            policy_version=int(props["scenaug/policy_version"]),
            scores=json.loads(props["scenaug/scores"]),
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise PolicyFileError(f"{path}: scenaug metadata incomplete or malformed ({exc!r})") from exc


class OnnxPolicy:
    """The deterministic policy tanh(mu(s)) in onnxruntime, one thread (a robot's small CPU)."""

    def __init__(self, session: ort.InferenceSession, info: PolicyInfo) -> None:
        self.session, self.info = session, info

    @classmethod
    def load(cls, path: str | Path) -> OnnxPolicy:
        path = Path(path)
        if not path.is_file():
            raise PolicyFileError(f"{path}: no such file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        try:
            session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors for a bad file
            raise PolicyFileError(f"{path}: not a loadable ONNX model ({str(exc).splitlines()[0][:200]})") from exc
        return cls(session, _info(dict(session.get_modelmeta().custom_metadata_map), path))

    def run(self, obs: npt.NDArray[np.floating]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """(action, velocity) for a batch (N, dim) as given (no clipping): the parity path."""
        action, velocity = self.session.run(["action", "velocity"], {"observation": np.asarray(obs, dtype=np.float32)})
        return np.asarray(action), np.asarray(velocity)

    def act(self, obs: npt.NDArray[np.floating]) -> tuple[npt.NDArray[np.float32], tuple[float, float]]:
        """Action (2,) and (v, w) for one observation, clipped into the trained limits first."""
        x = clip_observation(obs, self.info.layout)[None, :]
        action, velocity = self.run(x)
        return action[0], (float(velocity[0, 0]), float(velocity[0, 1]))
