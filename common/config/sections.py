"""Typed configuration for every scenaug component.

One frozen dataclass per component, grouped in :class:`Config`. Values load
from a TOML file (a preset name or a path) and then from ``--set
section.key=value`` overrides, so that a run is fully described by one file
plus a few visible edits. Every field is validated in ``__post_init__`` and
errors name the offending key, because a typo in a 10-hour run's config should
fail in the first second, not at the first evaluation.

    >>> cfg = load_config("sac_saug", ["augment.max_scale=2.5"])
    >>> cfg.augment.max_scale
    2.5
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from scenaug.common.errors import ConfigError
from scenaug.common.config.method import (
    AlgorithmConfig,
    DDPGConfig,
    EvalConfig,
    PretrainConfig,
    ReplayConfig,
    ScheduleConfig,
    ValidationConfig,
)
from scenaug.common.config.typed import build_dataclass, check_choices, merge_override, parse_override
from scenaug.common.config.typed import check as _check, check_positive
from scenaug.common.wire.messages import id_problem

RewardKind = Literal["sparse", "dense"]
Device = Literal["cpu", "cuda", "auto"]
SACImpl = Literal["fused", "autograd"]


@dataclass(frozen=True)
class EnvConfig:
    """The simulated navigation world (robot, LiDAR, episodes, rewards)."""

    map: str = "env1"
    """Map name (see `scenaug maps`), a map .json file, or a ROS map .yaml (converted once, then cached)."""
    robot_radius_m: float = 0.2
    """Radius of the full-size robot; the simulated one is robot_radius_m / rho."""
    control_period_s: float = 0.2
    """Each action is held for this long and integrated as an exact arc."""
    lidar_range_m: float = 5.0
    """LiDAR max range; a missing return reads as this value unless lidar_no_return_m is set."""
    lidar_no_return_m: float = 0.0
    """What a beam with no return reads; 0 means lidar_range_m. The authors' code: a 20 m
    range whose misses read 5 m (lidar_range_m=20, lidar_no_return_m=5)."""
    lidar_beams: int = 1080
    """Number of LiDAR beams over the field of view."""
    lidar_fov_deg: float = 270.0
    """LiDAR field of view, centred forward."""
    pooled_beams: int = 30
    """Min-pooled sectors in the observation (each covers lidar_beams / pooled_beams beams)."""
    v_max: float = 0.5
    """Upper limit of the (imagined) linear velocity, m/s."""
    w_max: float = math.pi / 2
    """Upper limit of |angular velocity|, rad/s."""
    goal_dist_max_m: float = 10.0
    """Clip for the (imagined) goal distance in the observation (Eq. 10's T(s)); also its
    input normalisation in the networks."""
    goal_distance_cap_m: float = 0.0
    """Ablation: clip the observed goal distance (after Eq. 10's rho scaling) at this value too,
    so a farther goal looks like one this far; 0 = off. Applies in training, every evaluation
    and the exported ONNX policy (``augment.ObsLayout``); the normalisation keeps goal_dist_max_m."""
    goal_tolerance_m: float = 0.2
    """The goal is reached when the imagined distance drops below this."""
    goal_window_m: float = 8.0
    """Training goals are sampled in free space within this square window centred on the robot."""
    max_steps: int = 200
    """Training step cap for rho = 1."""
    scale_max_steps_with_rho: bool = True
    """Use ceil(max_steps * rho) in augmented episodes: the imagined world is rho times larger."""
    eval_max_steps: int = 800
    """T_max of the evaluation score S = 1 - 2 T_s / T_max."""
    reward: RewardKind = "sparse"
    """'sparse' (+reach, crash) or 'dense' (sparse plus dense_coef * progress)."""
    reach_reward: float = 10.0
    crash_reward: float = -10.0
    dense_coef: float = 2.0
    """c1 in the dense reward c1 * (d_t - d_{t+1}), on imagined distances."""
    time_penalty: float = 0.0
    """Constant subtracted every step (the paper's optional c3)."""

    def __post_init__(self) -> None:
        check_choices(self, "env.")
        p = "env."
        check_positive(self, p, "robot_radius_m", "control_period_s", "lidar_range_m")
        _check(
            0 <= self.lidar_no_return_m <= self.lidar_range_m,
            p + "lidar_no_return_m",
            f"must be in [0, lidar_range_m = {self.lidar_range_m}]",
            self.lidar_no_return_m,
        )
        _check(self.lidar_beams > 0, p + "lidar_beams", "must be > 0", self.lidar_beams)
        _check(0 < self.lidar_fov_deg <= 360, p + "lidar_fov_deg", "must be in (0, 360]", self.lidar_fov_deg)
        _check(
            self.pooled_beams > 0 and self.lidar_beams % self.pooled_beams == 0,
            p + "pooled_beams",
            f"must divide lidar_beams ({self.lidar_beams})",
        )
        check_positive(self, p, "v_max", "w_max", "goal_dist_max_m")
        _check(self.goal_distance_cap_m >= 0, p + "goal_distance_cap_m", "must be >= 0 (0 = off)", self.goal_distance_cap_m)
        check_positive(self, p, "goal_tolerance_m", "goal_window_m", "max_steps", "eval_max_steps")
        _check(self.time_penalty >= 0, p + "time_penalty", "must be >= 0 (it is subtracted)", self.time_penalty)


@dataclass(frozen=True)
class AugmentConfig:
    """Scenario augmentation (Eq. 10-12)."""

    enabled: bool = False
    """Off gives plain SAC (rho = 1 always)."""
    probability: float = 0.5
    """P in Eq. 12: an episode is augmented with this probability."""
    max_scale: float = 3.0
    """M in Eq. 12: rho ~ U[1, M] for an augmented episode."""
    pinned_fraction: float = 0.0
    """Ablation, a mixed fleet: this share of the worlds acts at rho = 1 always, the rest draw
    Eq. 12. `scenaug train` (also --seeds K): world w of each run's W is pinned iff
    w < round(f * W); `scenaug launch`: actor i of N iff i < round(f * N) (round half up), the
    launcher setting augment.pinned on it. 0 = off."""
    pinned: bool = False
    """Pin every world of this process at rho = 1 (set per actor by `scenaug launch` from
    pinned_fraction; give it to an actor you start yourself). A pinned world runs exactly as with
    enabled = false: it still draws, and discards, its two Eq. 12 numbers every episode."""

    def __post_init__(self) -> None:
        _check(0.0 <= self.pinned_fraction <= 1.0, "augment.pinned_fraction", "must be in [0, 1]", self.pinned_fraction)
        _check(0.0 <= self.probability <= 1.0, "augment.probability", "must be in [0, 1]", self.probability)
        _check(self.max_scale >= 1.0, "augment.max_scale", "must be >= 1", self.max_scale)


@dataclass(frozen=True)
class NetworkConfig:
    """Policy, value and twin-Q networks (three hidden dense layers each)."""

    hidden_units: int = 100
    hidden_layers: int = 3
    policy_dropout: float = 0.1
    """Dropout on the policy's hidden layers; 0 gives the paper's *_v2 variants."""
    leaky_relu_slope: float = 0.01
    log_std_min: float = -20.0
    log_std_max: float = 2.0

    def __post_init__(self) -> None:
        check_positive(self, "network.", "hidden_units", "hidden_layers")
        _check(0.0 <= self.policy_dropout < 1.0, "network.policy_dropout", "must be in [0, 1)", self.policy_dropout)
        _check(self.log_std_min < self.log_std_max, "network.log_std_min", "must be < log_std_max", self.log_std_min)
        _check(0.0 <= self.leaky_relu_slope < 1.0, "network.leaky_relu_slope", "must be in [0, 1)", self.leaky_relu_slope)


@dataclass(frozen=True)
class SACConfig:
    """Delayed SAC hyper-parameters (authors' values as defaults)."""

    alpha: float = 0.01
    """Entropy temperature; the initial value when auto_alpha is on."""
    auto_alpha: bool = False
    """Tune alpha towards target_entropy (Haarnoja et al. 2018b)."""
    target_entropy: float = -2.0
    """Target policy entropy for auto_alpha; -|A| by convention."""
    lr: float = 1e-4
    batch_size: int = 100
    gamma: float = 0.99
    tau: float = 0.005
    policy_delay: int = 2
    """The policy updates on every policy_delay-th critic update (TD3-style)."""
    target_update_every: int = 2
    """The target net (delayed SAC: V; SAC-v2: the twin Qs) moves on every this-many-th critic
    update. 2 is the authors' code; 1 moves it on every update, as SB3 and CleanRL do."""
    device: Device = "cpu"
    """'auto' picks CUDA when available."""
    impl: SACImpl = "fused"
    """'fused': hand-written gradients, fastest, for exactly the shipped MLPs;
    'autograd': the same update with torch autograd, for users who change the networks."""

    def __post_init__(self) -> None:
        check_choices(self, "sac.")
        check_positive(self, "sac.", "alpha", "lr", "batch_size")
        _check(0.0 <= self.gamma < 1.0, "sac.gamma", "must be in [0, 1)", self.gamma)
        _check(0.0 < self.tau <= 1.0, "sac.tau", "must be in (0, 1]", self.tau)
        _check(self.policy_delay >= 1, "sac.policy_delay", "must be >= 1", self.policy_delay)
        _check(self.target_update_every >= 1, "sac.target_update_every", "must be >= 1", self.target_update_every)
        if self.device == "cuda":
            _check_cuda()


def _check_cuda() -> None:
    """sac.device = 'cuda' must be usable here: say so when the config loads, not in a
    traceback at the first tensor (torch is imported lazily: the robot extra has none)."""
    try:
        import torch
    except ImportError:  # pragma: no cover - a torch-free install never trains
        return
    if not torch.cuda.is_available():
        why = "this torch build has no CUDA" if not torch.backends.cuda.is_built() else "no CUDA device is visible"
        raise ConfigError(
            f"sac.device: 'cuda' is not available here ({why}; torch {torch.__version__}); "
            "use sac.device=cpu, or auto to take CUDA when there is one"
        )


@dataclass(frozen=True)
class WarmupConfig:
    pid_episodes: int = 100
    """The PID guide drives this many episodes (fleet-wide) before the policy."""
    pid_gain_x: float = 1.0
    pid_gain_y: float = 1.0
    pid_turn_behind: bool = True
    """With the goal behind, turn at full rate towards its side; false gives the authors'
    plain law, which stalls when the goal is straight behind."""

    def __post_init__(self) -> None:
        _check(self.pid_episodes >= 0, "warmup.pid_episodes", "must be >= 0", self.pid_episodes)


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    """The run seed; every random stream derives from it (plus the actor id)."""
    steps: int = 1_000_000
    eval_interval: int = 2_000
    """Evaluate the 8 tasks every this many env steps (transitions taken in by the learner when
    distributed: the evaluator scores the first weights published past each multiple)."""
    checkpoint_interval: int = 10_000
    snapshot_interval: int = 0
    """Keep the policy of the first evaluation at or past each multiple of this many env steps as
    snapshots/policy-<env_steps>.pt (best.pt format; broad suites score them later); 0 = off."""
    run_dir: str = "runs"
    run_id: str = ""
    """Empty picks a fresh id at start."""

    def __post_init__(self) -> None:
        _check(self.steps >= 0, "train.steps", "must be >= 0", self.steps)
        check_positive(self, "train.", "eval_interval", "checkpoint_interval")
        _check(self.snapshot_interval >= 0, "train.snapshot_interval", "must be >= 0", self.snapshot_interval)
        problem = id_problem(self.run_id) if self.run_id else None  # it names runs/<run_id>/ and every key
        _check(problem is None, "train.run_id (--run-id)", str(problem))


# The process around the learning: the rate limiter, the distributed runtime (transport,
# batching, publishing, supervision) and the monitor.

RerunSink = Literal["off", "save", "spawn", "connect", "serve"]

IP_PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws")
"""zenoh's link protocols whose address is ``<host>:<port>``."""
PATH_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
"""zenoh's other link protocols (a path or a device: not checked further here)."""


def endpoint_problem(endpoint: str) -> str | None:
    """What is wrong with a zenoh endpoint (``<protocol>/<address>[?<metadata>][#<config>]``),
    or None. Checked with the config, so that ``--listen foo:bar`` is one line naming the
    flag's value and the expected form, not zenoh's ``Json5Err(Message {...})`` from
    deep inside the session open, after the run directory was made.

        >>> endpoint_problem("tcp/127.0.0.1:7447") is None, endpoint_problem("tls/[::1]:7447") is None
        (True, True)
        >>> endpoint_problem("foo:bar")
        'no protocol: expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447'
        >>> endpoint_problem("tcp/localhost")
        "no port in 'localhost': expected <host>:<port>, e.g. tcp/127.0.0.1:7447"
    """
    protocol, slash, rest = endpoint.partition("/")
    if not slash or not protocol:
        return "no protocol: expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447"
    if protocol in PATH_PROTOCOLS:
        return None if rest else f"no address after {protocol}/"
    if protocol not in IP_PROTOCOLS:
        return f"unknown protocol {protocol!r}: one of {', '.join(IP_PROTOCOLS + PATH_PROTOCOLS)}"
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host, colon, port = address.rpartition(":")
    if not colon:
        return f"no port in {address!r}: expected <host>:<port>, e.g. {protocol}/127.0.0.1:7447"
    if not host or host == "[]":
        return f"no host in {address!r}: expected <host>:<port>, e.g. {protocol}/127.0.0.1:{port or 7447}"
    if ":" in host and not (host.startswith("[") and host.endswith("]")):
        return f"IPv6 host in {address!r} without brackets: write {protocol}/[{host}]:{port}"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"port {port!r} in {address!r}: expected a number from 0 to 65535"
    return None


@dataclass(frozen=True)
class LimiterConfig:
    """Reverb-style rate limiter on updates per inserted transition."""

    target_ratio: float = 1.0
    """Target updates per inserted transition (the paper's one update per env step)."""
    tolerance: float = 500.0
    """Allowed drift, in updates, before one side waits for the other."""
    credit_batch: int = 64
    """Credit is granted to actors in chunks of this many transitions."""
    max_incarnations: int = 64
    """Actor incarnations the learner admits at once (live, or gone less than
    ``forget_after_s`` ago); a join beyond is refused until one goes. Each actor id has
    at most one live incarnation (a second process with that id is refused), and under
    ``scenaug secure-router`` an account is one actor id, so this bounds the fleet (the
    shipped router's shared ``actor`` account) and everything the learner keeps per identity."""
    idle_credit_s: float = 10.0
    """Credit an incarnation holds and has not used for this long stops counting against
    the insert cap, so a live actor that never sends cannot stop the others' grants."""
    forget_after_s: float = 300.0
    """An admitted incarnation whose token has been gone this long is forgotten: its key, credit
    and exactly-once state go (its counts stay in the totals); it would have to join again."""

    def __post_init__(self) -> None:
        _check(self.target_ratio > 0, "limiter.target_ratio", "must be > 0", self.target_ratio)
        _check(self.tolerance >= 0, "limiter.tolerance", "must be >= 0", self.tolerance)
        check_positive(self, "limiter.", "credit_batch", "max_incarnations", "idle_credit_s", "forget_after_s")


@dataclass(frozen=True)
class RuntimeConfig:
    """Distributed runtime: transport, batching, publishing, supervision."""

    listen: str = "tcp/127.0.0.1:7447"
    """The learner's router endpoint."""
    connect: str = "tcp/127.0.0.1:7447"
    """Where actors and the evaluator connect."""
    zenoh_config: str = ""
    """Optional zenoh JSON5 config file layered under the fields above."""
    transition_batch: int = 32
    """Transitions per message from an actor."""
    publish_every_updates: int = 50
    """Broadcast policy weights every this many learner updates."""
    worlds_per_actor: int = 1
    checkpoint_period_s: float = 120.0
    max_checkpoint_failures: int = 0
    """Stop the learner cleanly (summary written, exit 1) after this many consecutive
    failed checkpoint writes (a full or failing disk); 0 keeps training and retrying."""
    max_message_bytes: int = 16 * 1024 * 1024
    unacked_max_rows: int = 16_384
    """Sent transitions an actor keeps until the learner acknowledges them as persisted, to
    resend them to a restarted learner; when full the actor waits, it never drops one
    (314 bytes a transition with the 34-value observation: 5 MB at the default)."""
    lockstep: bool = False
    """Deterministic mode for a 1-actor run (a reproducible launch, bit for bit): the learner
    takes in one actor batch per pass, runs exactly the updates the schedule makes due for it
    (no tolerance band, no per-pass cap), publishes, and says in its Control which policy
    version follows that batch; the actor, after each batch, waits until it has loaded that
    version before acting on. Slower (a round trip per batch), and only reproducible with one
    actor: off, who runs ahead follows the processes' timing."""

    def __post_init__(self) -> None:
        for key, flag, endpoint in (("listen", "--listen", self.listen), ("connect", "--connect", self.connect)):
            problem = endpoint_problem(endpoint)
            _check(problem is None, f"runtime.{key} ({flag}) {endpoint!r}", f"not a zenoh endpoint: {problem}")
        check_positive(
            self, "runtime.", "unacked_max_rows", "transition_batch", "publish_every_updates", "worlds_per_actor",
            "checkpoint_period_s",
        )
        _check(
            self.max_checkpoint_failures >= 0, "runtime.max_checkpoint_failures", "must be >= 0",
            self.max_checkpoint_failures,
        )
        _check(self.max_message_bytes > 0, "runtime.max_message_bytes", "must be > 0", self.max_message_bytes)


@dataclass(frozen=True)
class MonitorConfig:
    rerun: RerunSink = "off"
    rerun_url: str = ""
    """Viewer or gRPC URL for rerun = 'connect'."""
    world_view_every_steps: int = 50
    """Subsample the live world view so logging stays under 5% of actor steps/s."""

    def __post_init__(self) -> None:
        check_choices(self, "monitor.")
        _check(self.world_view_every_steps > 0, "monitor.world_view_every_steps", "must be > 0", self.world_view_every_steps)


@dataclass(frozen=True)
class Config:
    """The whole run. Sections map one-to-one onto TOML tables."""

    name: str = "sac_sr"
    algorithm: AlgorithmConfig = field(default_factory=AlgorithmConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    warmup: WarmupConfig = field(default_factory=WarmupConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    limiter: LimiterConfig = field(default_factory=LimiterConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)

    def __post_init__(self) -> None:
        # Combinations that would deadlock the credit loop (see learner/rate_limiter.py).
        _check(
            self.runtime.transition_batch <= self.limiter.credit_batch,
            "runtime.transition_batch",
            f"must be <= limiter.credit_batch ({self.limiter.credit_batch}): an actor batch must fit one credit grant",
        )
        _check(
            self.runtime.unacked_max_rows >= self.runtime.transition_batch,
            "runtime.unacked_max_rows",
            f"must be >= runtime.transition_batch ({self.runtime.transition_batch}): an actor must hold one batch",
        )
        needed = (self.limiter.target_ratio * self.limiter.credit_batch + 1) / 2
        _check(
            self.limiter.tolerance >= needed,
            "limiter.tolerance",
            f"must be >= (target_ratio * credit_batch + 1) / 2 = {needed:g}, or no credit grant ever fits",
        )


PRESETS = (
    "sac_sr", "sac_dr", "sac_saug", "sac_pret", "sac_sr_v2", "sac_saug_v2", "sacv2_sr", "sacv2_saug", "ddpg_sg",
    "sac_saug_mixed", "sac_sr_goalcap",
)


def preset_path(name: str) -> Path:
    """The packaged TOML file of a preset, for users to copy."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    return Path(str(resources.files("scenaug.common.config") / "presets" / f"{name}.toml"))


def read_toml(source: str | Path) -> dict[str, Any]:
    """Read a preset by name or a TOML file by path."""
    text_source = str(source)
    path = preset_path(text_source) if text_source in PRESETS else Path(text_source)
    if not path.is_file():
        raise ConfigError(
            f"config {text_source!r}: no such file or preset; presets: {', '.join(PRESETS)}"
        )
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {path}: invalid TOML: {exc}") from exc


def load_config(
    source: str | Path | dict[str, Any] | None = None, overrides: list[str] | None = None
) -> Config:
    """Load a preset, a TOML file or a saved :func:`to_dict` (e.g. from a
    checkpoint), then apply ``section.key=value`` overrides; all validated."""
    if isinstance(source, dict):
        data: dict[str, Any] = copy.deepcopy(source)
    else:
        data = read_toml(source) if source is not None else {}
    for text in overrides or []:
        path, value = parse_override(text)
        merge_override(data, path, value)
    return build_dataclass(Config, data, "")


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (for checkpoints, wire stats and display)."""
    return dataclasses.asdict(cfg)
