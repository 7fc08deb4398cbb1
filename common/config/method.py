"""Config sections that say which method trains: the algorithm, its stages and
how a model is chosen. Re-exported by :mod:`scenaug.common.config.sections`, which
groups every section in :class:`~scenaug.common.config.sections.Config`.

* ``[algorithm]``: which learner/agent pair runs, by a name of the algorithm
  registry (:data:`BUILT_IN` and the ``scenaug.algorithms`` entry points).
* ``[replay]``, ``[schedule]``: what the learner keeps and when it updates.
* ``[pretrain]``: SAC_PreT's first stage (another map for a number of env steps).
* ``[validation]``: the seeded start/goal pairs on the training map that
  ``best.pt`` is chosen on, so that model selection never sees the test tasks.
* ``[eval]``: the test tasks every evaluation scores (by default: the training map's).
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Literal

from scenaug.common.config.typed import check, check_choices, check_non_negative, check_positive
from scenaug.common.errors import ConfigError

ScheduleMode = Literal["episode_end", "ratio"]
ENTRY_POINT_GROUP = "scenaug.algorithms"
"""Installed distributions add algorithms here: ``name = "module:SPEC"``, SPEC an :class:`AlgorithmSpec`."""


@dataclass(frozen=True)
class AlgorithmSpec:
    """One line of the algorithm registry: where an algorithm's two halves live (its folder,
    ``common/algorithms/<name>/`` for the built-in ones) and the few facts the loops, the
    join check and the exporter need of it, so that none of them tests a name. The halves
    are ``"module:function"`` strings, each ``f(cfg, layout, seed)``, imported only when
    built: an actor imports the acting module alone, and config imports neither."""

    name: str
    """The ``algorithm.name`` it answers to."""
    learning: str
    """Builds its :class:`~scenaug.common.algorithms.interface.Algorithm` (the learner side only)."""
    acting: str
    """Builds its :class:`~scenaug.common.algorithms.interface.Agent` (what actors, evaluators and ``scenaug eval`` run)."""
    section: str = "sac"
    """The config section of its hyper-parameters; ``<section>.batch_size`` is its minibatch size."""
    replay: Literal["uniform", "prioritized"] = "uniform"
    """Its replay (prioritized: ``update`` leaves |TD errors| in ``priorities()``)."""
    acting_keys: tuple[str, ...] = ()
    """Keys of ``section`` its agent reads: a joining actor must agree with the learner on them."""
    onnx_policy: bool = False
    """Its ``policy_weights`` are a :class:`~scenaug.common.networks.Policy`, which ``scenaug export`` writes as ONNX."""
    stackable: bool = False
    """``--seeds K`` steps its K members at once on the stacked engine (learner/stacked/)."""

    def load(self, half: str) -> Callable[..., Any]:
        """The factory ``half`` ("learning" or "acting") names."""
        return _resolve(getattr(self, half), f"algorithm {self.name!r}: its {half} half")


def _resolve(ref: str, what: str) -> Any:
    """The object ``"module:attr"`` names; ConfigError (one line) if it does not import."""
    module, _, attr = ref.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{what} {ref!r} does not load: {exc}") from exc


_SAC = "scenaug.common.algorithms.sac"
_DDPG_ACTING = ("ou_sigma", "ou_theta", "ou_dt", "noise_end_steps", "switch_hold_steps",
                "switch_decay_start_steps", "switch_decay_end_steps", "oa_threshold_m")  # fmt: skip
BUILT_IN = (
    AlgorithmSpec("delayed_sac", f"{_SAC}.reference:make_learner", f"{_SAC}.acting:make_agent", onnx_policy=True, stackable=True),
    AlgorithmSpec("sac_v2", "scenaug.common.algorithms.sac_v2.learning:make_learner", f"{_SAC}.acting:make_agent", onnx_policy=True),
    AlgorithmSpec("ddpg_sg", "scenaug.common.algorithms.ddpg_sg.learning:make_learner",
                  "scenaug.common.algorithms.ddpg_sg.acting:make_ddpg_sg_agent", "ddpg", "prioritized",
                  tuple(f"ddpg.{k}" for k in _DDPG_ACTING)),  # fmt: skip
)
"""The registry's lines for the algorithms that ship with scenaug."""


@functools.cache
def algorithms() -> dict[str, AlgorithmSpec]:
    """Every registered algorithm by name: :data:`BUILT_IN`, then the installed
    ``scenaug.algorithms`` entry points (read once, on first use)."""
    found = {spec.name: spec for spec in BUILT_IN}
    for point in entry_points(group=ENTRY_POINT_GROUP):
        spec = _resolve(point.value, f"entry point {point.name} ({ENTRY_POINT_GROUP})")
        if not isinstance(spec, AlgorithmSpec):
            raise ConfigError(f"entry point {point.name} = {point.value!r} ({ENTRY_POINT_GROUP}) is not an AlgorithmSpec")
        if spec.name in found:
            raise ConfigError(f"entry point {point.name} = {point.value!r} registers {spec.name!r} a second time")
        found[spec.name] = spec
    return found


def algorithm_spec(name: str) -> AlgorithmSpec:
    """The registry line of ``name``; ConfigError naming the known ones."""
    known = algorithms()
    if name not in known:
        raise ConfigError(f"algorithm.name: {name!r} is not one of {', '.join(map(repr, known))}")
    return known[name]


@dataclass(frozen=True)
class AlgorithmConfig:
    name: str = "delayed_sac"
    """A registered algorithm: 'delayed_sac': the paper's learner (policy, V and its
    target, twin Q; ``[sac]``); 'sac_v2': SAC as in SB3 and CleanRL (twin target Qs,
    no V; ``[sac]``); 'ddpg_sg': DDPG with stochastic guidance (Xie et al. 2020;
    ``[ddpg]``); or one an installed plugin registers (README, "Adding an algorithm")."""

    def __post_init__(self) -> None:
        algorithm_spec(self.name)


@dataclass(frozen=True)
class DDPGConfig:
    """DDPG_SG's own hyper-parameters (Xie et al. 2020; defaults are the published code's values)."""

    actor_lr: float = 1e-4
    """Adam step size of the deterministic actor μ_θ."""
    critic_lr: float = 1e-3
    """Adam step size of the critic Q_φ."""
    gamma: float = 0.99
    """Discount of the critic's TD target (and of the switch's episode return)."""
    tau: float = 0.001
    """Polyak rate of both target networks, applied on every update."""
    batch_size: int = 32
    """Minibatch size of one update."""
    ou_sigma: float = 0.1
    """Volatility of the Ornstein-Uhlenbeck exploration noise."""
    ou_theta: float = 0.2
    """Mean-reversion rate of the OU noise."""
    ou_dt: float = 0.1
    """Time step of the OU process (the code's DELTA)."""
    noise_end_steps: int = 100_000
    """OU noise is added while the run's env-step count is below this (the code's NOISE_MAX_STEP)."""
    per_alpha: float = 0.6
    """Prioritized replay: priority = min(|TD error| + eps, 1) ** alpha."""
    per_beta: float = 0.4
    """Initial importance-sampling exponent; grows by per_beta_increment per sample to 1."""
    per_beta_increment: float = 0.001
    """Added to the IS exponent at every ``sample`` call (capped at 1)."""
    per_epsilon: float = 0.01
    """Added to |TD error| so that no transition's priority is zero."""
    switch_lr: float = 1e-3
    """Adam step size of the switch and its baselines (the code shares the critic's rate)."""
    baseline_rate: float = 10.0
    """Weight of the baselines' squared-error loss in the switch objective (the code's baseline_rate)."""
    baseline_hidden: int = 500
    """Width of the two sigmoid layers of the data-dependent baseline b_x(s) (the code's n_hidden)."""
    control_variance: bool = True
    """Subtract the learned baselines from the return (false: plain REINFORCE, the code's flag)."""
    switch_hold_steps: int = 5
    """The switch decides on steps t with t % hold == 0 and its choice holds in between (LASER_HIST + 2)."""
    switch_decay_start_steps: int = 70_000
    """Until this many env steps the switch's choice is always executed."""
    switch_decay_end_steps: int = 80_000
    """From here on only the policy acts; in between the choice is executed with a linearly falling probability."""
    oa_threshold_m: float = 1.2
    """The obstacle-avoidance controller turns when the nearest frontal range is under this (imagined m)."""
    max_episode_steps: int = 2_000
    """The switch's episode buffers drop an episode longer than this (no unbounded memory)."""
    idle_source_steps: int = 20_000
    """Drop a source's unfinished episodes after this many observed transitions without news from it."""

    def __post_init__(self) -> None:
        check_positive(
            self, "ddpg.", "actor_lr", "critic_lr", "ou_sigma", "ou_theta", "ou_dt", "per_epsilon", "switch_lr",
            "oa_threshold_m",
        )
        check(0.0 <= self.gamma < 1.0, "ddpg.gamma", "must be in [0, 1)", self.gamma)
        check(0.0 < self.tau <= 1.0, "ddpg.tau", "must be in (0, 1]", self.tau)
        check(self.batch_size > 0, "ddpg.batch_size", "must be > 0", self.batch_size)
        check(0.0 <= self.per_alpha <= 1.0, "ddpg.per_alpha", "must be in [0, 1]", self.per_alpha)
        check(0.0 <= self.per_beta <= 1.0, "ddpg.per_beta", "must be in [0, 1]", self.per_beta)
        check_non_negative(self, "ddpg.", "per_beta_increment", "noise_end_steps", "baseline_rate")
        check_positive(self, "ddpg.", "baseline_hidden", "switch_hold_steps")
        check(self.switch_decay_start_steps >= 0, "ddpg.switch_decay_start_steps", "must be >= 0",
              self.switch_decay_start_steps)
        check(self.switch_decay_end_steps > self.switch_decay_start_steps, "ddpg.switch_decay_end_steps",
              "must be > switch_decay_start_steps", self.switch_decay_end_steps)
        check_positive(self, "ddpg.", "max_episode_steps", "idle_source_steps")


@dataclass(frozen=True)
class PretrainConfig:
    """SAC_PreT's stage 1: train on ``map`` for ``steps`` env steps, then on ``env.map``."""

    map: str = ""
    """Empty: no pre-training stage."""
    steps: int = 0
    keep_replay: bool = True
    """Carry stage 1's transitions into stage 2 (the paper's reading: one agent
    keeps training, so its memory stays); false empties the replay at the switch."""

    def __post_init__(self) -> None:
        check(self.steps >= 0, "pretrain.steps", "must be >= 0", self.steps)
        check(bool(self.map) == (self.steps > 0), "pretrain.map", "pretrain.map and pretrain.steps go together")


@dataclass(frozen=True)
class ReplayConfig:
    capacity: int = 500_000
    min_size: int = 1_000
    """No update runs before the buffer holds this many transitions."""
    save_with_checkpoint: bool = False
    """Also put the replay buffer in every checkpoint (large; ``scenaug eval`` then reads it
    too). Not needed to keep the replay across a resume: with ``persist`` (the default) the
    serial trainers write it beside the checkpoint and the learner rebuilds it from its
    replay log; a replay in the checkpoint is loaded only when there is no log."""
    persist: bool = True
    """Serial trainers (``scenaug train``, also ``--seeds K``): write the replay beside every
    checkpoint, ``checkpoint.replay.pt`` (learner/replay/snapshot.py: atomic, pickle-free,
    digest-checked, the previous one kept), so that ``--resume`` continues with the replay of
    the checkpoint it resumes (a missing or damaged one: one warning line, an empty replay).
    Disk: up to twice ``4 * (2 * obs + act + 2)`` bytes per stored row (the previous copy).
    False: a resume starts from an empty replay, and says so.

    Distributed learner: append every accepted transition, with its (identity, sequence
    number), to the replay log ``runs/<run>/replay/`` (learner/replay/log.py) and acknowledge
    to each actor only what is on disk, so that a kill -9 loses nothing: ``--resume``
    rebuilds the replay (its newest ``capacity`` rows) from the log, and the actors resend
    what was not acknowledged. Disk: under ``capacity + chunk_rows`` rows of
    ``4 * (2 * obs + act + 2) + 20`` bytes (308 B with the 34-value observation: 159 MB at
    the default capacity). False: acknowledged on arrival, lost with the process."""
    fsync_period_s: float = 1.0
    """How often the replay log is fsynced and acknowledged (``persist``): an actor holds up
    to this long of transitions (at most ``runtime.unacked_max_rows``) until then."""
    chunk_rows: int = 16_384
    """Rows per chunk file of the replay log; a chunk is deleted whole once every row in it
    is older than the newest ``capacity`` (and than the last checkpoint). A log keeps the
    chunk size it was created with."""

    def __post_init__(self) -> None:
        check(self.capacity > 0, "replay.capacity", "must be > 0", self.capacity)
        check(0 <= self.min_size <= self.capacity, "replay.min_size", "must be in [0, capacity]", self.min_size)
        check_positive(self, "replay.", "fsync_period_s", "chunk_rows")


@dataclass(frozen=True)
class ScheduleConfig:
    """When updates run: the paper's T updates at episode end, or a fixed ratio."""

    mode: ScheduleMode = "episode_end"
    updates_per_step: float = 1.0
    """Updates per env step in 'ratio' mode (serial trainer; the distributed learner uses limiter.target_ratio)."""

    def __post_init__(self) -> None:
        check_choices(self, "schedule.")
        check(self.updates_per_step > 0, "schedule.updates_per_step", "must be > 0", self.updates_per_step)


@dataclass(frozen=True)
class ValidationConfig:
    """The validation suite on the training map that ``best.pt`` is chosen on.

    ``tasks`` seeded start/goal pairs in the free space of ``env.map`` (the map
    the run is finally trained on; SAC_PreT's too), none near an Env1 test
    task, scored like the test tasks at every evaluation. Selecting on them
    keeps the 8 reported tasks out of model selection.

    Why 16 tasks: S is in [-1, 1] and its spread over tasks is about 0.8, so
    the standard error of the mean is about 0.8 / sqrt(N): 0.28 with 8 tasks,
    0.2 with 16, 0.14 with 32. 16 tells apart policies whose mean S differs by
    about 0.4 (two standard errors), which is what picking a checkpoint among
    evaluations needs, while costing at most twice the 8 test tasks. Most
    validation tasks are shorter than the test tasks (``max_distance_m``),
    and a crash ends an episode early, so in practice it costs less: only
    timeouts run the full ``env.eval_max_steps``.
    """

    tasks: int = 16
    """Number of start/goal pairs (names ``val/00``, ``val/01``, ...)."""
    seed: int = 0
    """Seeds the suite, independently of ``train.seed``: runs with different
    seeds are selected on the same tasks, so their best.pt are comparable."""
    min_distance_m: float = 3.0
    """Shortest straight start-goal distance (shorter tasks say little)."""
    max_distance_m: float = 8.0
    """Longest straight start-goal distance (keeps an evaluation affordable)."""
    clearance_margin_m: float = 0.1
    """Start and goal are clear of every obstacle by the robot radius plus this."""
    min_test_separation_m: float = 0.5
    """No task has both its start and its goal within this of a test task's."""

    def __post_init__(self) -> None:
        check(self.tasks > 0, "validation.tasks", "must be > 0", self.tasks)
        check(self.seed >= 0, "validation.seed", "must be >= 0", self.seed)
        check(self.min_distance_m > 0, "validation.min_distance_m", "must be > 0", self.min_distance_m)
        check(
            self.max_distance_m >= self.min_distance_m, "validation.max_distance_m",
            "must be >= validation.min_distance_m", self.max_distance_m,
        )  # fmt: skip
        check(self.clearance_margin_m >= 0, "validation.clearance_margin_m", "must be >= 0", self.clearance_margin_m)
        check(self.min_test_separation_m >= 0, "validation.min_test_separation_m", "must be >= 0",
              self.min_test_separation_m)  # fmt: skip


@dataclass(frozen=True)
class EvalConfig:
    """The test tasks every evaluation of a run scores: eval.jsonl's ``scores``, the reported S.

    By default they follow the training map (``env.map``;
    :func:`scenaug.common.maps.eval_suites.chosen_test_suite`): on a built-in map (env1 ... env4) the
    paper's 8 tasks (``paper8``, 2 on each of Env1-Env4); on any other map (a user's,
    or one imported with ``scenaug maps import``) the tasks stored in it, as
    ``scenaug eval --map`` scores them (suite ``map:<name>``), and the trainer says so
    when it starts. ``best.pt`` is still chosen on ``[validation]``, never on these.
    """

    suite: str = ""
    """A suite name (``scenaug maps suites``: paper8, env2-50, ...) or a suite .json; empty:
    follow ``env.map``: paper8 on a built-in map, else the tasks stored in the training map."""
