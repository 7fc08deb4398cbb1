"""Updates per second of the delayed-SAC update, against two autograd baselines and SB3.

    .venv/bin/python bench/learner.py [--updates 300] [--rounds 5] [--threads 1] [--compile]

Contenders, batch 100, obs 34, act 2, at widths 100 (the authors') and 256:

* ``fused``: scenaug.common.algorithms.sac.learning.DelayedSAC.update (``sac.impl = "fused"``: Q1,
  Q2 and V as one stacked network, hand-written backward passes instead of
  autograd, one fused Adam on flat parameter tensors, foreach target update,
  one sync for metrics).
* ``tuned-autograd``: scenaug.common.algorithms.sac.reference.AutogradDelayedSAC.update
  (``sac.impl = "autograd"``): the same networks and update with autograd, tuned
  the ordinary ways: one fused Adam per role, one backward pass for
  J_Q1 + J_Q2 + J_V, one policy sample shared by y^V and J_π, foreach Polyak
  step, no policy graph on critic-only calls, one sync for metrics.
* ``plain``: a straightforward delayed SAC written below: separate nn.Sequential
  nets, one default Adam per net, separate backward passes, per-parameter
  Polyak loop and one .item() per metric.
* ``sb3``: Stable-Baselines3 SAC ``train(gradient_steps=N)``, when installed. It
  is SAC-v2 (twin Q with target Qs, no V net) and steps the actor on every
  update (SB3 has no policy delay), so it is a peer figure, not a baseline.

The fused update is reported against the stronger (faster) of the two
autograd baselines, named in the ratio line. Other processes share this
machine, so the contenders run interleaved in rounds and the median round is
reported.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from typing import Callable

import numpy as np
import torch
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.learner.replay.uniform import Batch, ReplayBuffer
from scenaug.common.algorithms.sac.reference import AutogradDelayedSAC
from scenaug.common.algorithms.sac.learning import DelayedSAC
from torch import nn

OBS, ACT, BATCH = 34, 2, 100
BASELINES = ("plain", "tuned-autograd")
"""The autograd baselines; the fused update is compared with the faster one."""


def _mlp(inp: int, out: int, width: int, dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(3):
        layers += [nn.Linear(inp if i == 0 else width, width), nn.LeakyReLU(0.01)]
        if dropout:
            layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers, nn.Linear(width, out))


class PlainDelayedSAC:
    """The textbook delayed SAC update, written the obvious way (the baseline)."""

    def __init__(self, width: int, lr: float = 1e-4, alpha: float = 0.01) -> None:
        self.pi = _mlp(OBS, 2 * ACT, width, dropout=0.1)
        self.v = _mlp(OBS, 1, width)
        self.v_targ = copy.deepcopy(self.v)
        self.q1, self.q2 = _mlp(OBS + ACT, 1, width), _mlp(OBS + ACT, 1, width)
        self.opts = [torch.optim.Adam(m.parameters(), lr=lr) for m in (self.pi, self.v, self.q1, self.q2)]
        self.alpha, self.gamma, self.tau, self.k = alpha, 0.99, 0.005, 0

    def _sample(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_std = self.pi(s).chunk(2, -1)
        log_std = log_std.clamp(-20, 2)
        dist = torch.distributions.Normal(mu, log_std.exp())
        u = dist.rsample()
        a = torch.tanh(u)
        logp = dist.log_prob(u).sum(-1) - torch.log(1 - a.pow(2) + 1e-6).sum(-1)
        return a, logp

    def update(self, b: Batch) -> dict[str, float]:
        s, a, r, s2, d = b
        self.k += 1
        with torch.no_grad():
            a_new, logp = self._sample(s)
            sa_new = torch.cat([s, a_new], -1)
            v_t = torch.min(self.q1(sa_new), self.q2(sa_new)).squeeze(-1) - self.alpha * logp
            y = r + self.gamma * (1 - d) * self.v_targ(s2).squeeze(-1)
        sa = torch.cat([s, a], -1)
        q1, q2 = self.q1(sa).squeeze(-1), self.q2(sa).squeeze(-1)
        lq1, lq2 = ((q1 - y) ** 2).mean(), ((q2 - y) ** 2).mean()
        lv = ((self.v(s).squeeze(-1) - v_t) ** 2).mean()
        for opt, loss in zip(self.opts[1:], (lv, lq1, lq2)):
            opt.zero_grad()
            loss.backward()
            opt.step()
        out = {"loss/q1": lq1.item(), "loss/q2": lq2.item(), "loss/v": lv.item(), "q/mean": q1.mean().item()}
        if self.k % 2 == 0:
            a_new, logp = self._sample(s)
            sa_new = torch.cat([s, a_new], -1)
            lpi = (self.alpha * logp - torch.min(self.q1(sa_new), self.q2(sa_new)).squeeze(-1)).mean()
            self.opts[0].zero_grad()
            lpi.backward()
            self.opts[0].step()
            out["loss/policy"] = lpi.item()
            out["policy/entropy"] = -logp.mean().item()
        with torch.no_grad():
            for p, pt in zip(self.v.parameters(), self.v_targ.parameters()):
                pt.mul_(1 - self.tau).add_(self.tau * p)
        return out


def _sb3_updater(width: int, replay: ReplayBuffer) -> tuple[Callable[[int], None] | None, str]:
    """SB3 SAC with its buffer filled from ours, or (None, reason)."""
    try:
        import gymnasium as gym
        from stable_baselines3 import SAC
    except Exception as exc:  # noqa: BLE001 - any import failure means "skip"
        return None, f"stable-baselines3 unavailable ({type(exc).__name__}: {exc})"
    obs_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (ACT,), np.float32)

    class _Env(gym.Env):
        observation_space, action_space = obs_space, act_space

        def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN202
            return np.zeros(OBS, np.float32), {}

        def step(self, action):  # noqa: ANN001, ANN202
            return np.zeros(OBS, np.float32), 0.0, False, False, {}

    kw = dict(net_arch=[width] * 3, activation_fn=nn.LeakyReLU)
    try:
        model = SAC("MlpPolicy", _Env(), batch_size=BATCH, learning_rate=1e-4, ent_coef=0.01,
                    buffer_size=len(replay), policy_kwargs=kw, device="cpu", verbose=0)
    except Exception as exc:  # noqa: BLE001 - an incompatible SB3 version means "skip"
        return None, f"stable-baselines3 SAC could not be built ({type(exc).__name__}: {exc})"
    table = replay.state_dict()["table"]
    n = len(replay)
    model.replay_buffer.observations[:n, 0] = table[:, :OBS]
    model.replay_buffer.actions[:n, 0] = table[:, OBS : OBS + ACT]
    model.replay_buffer.rewards[:n, 0] = table[:, OBS + ACT]
    model.replay_buffer.next_observations[:n, 0] = table[:, OBS + ACT + 1 : 2 * OBS + ACT + 1]
    model.replay_buffer.dones[:n, 0] = table[:, -1]
    model.replay_buffer.full = True
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, [""]))
    model._current_progress_remaining = 1.0
    return (lambda n_updates: model.train(gradient_steps=n_updates, batch_size=BATCH)), "sb3 " + __import__(
        "stable_baselines3"
    ).__version__


def _machine() -> str:
    return machine_line("torch") + f" | {torch.get_num_threads()} thread(s)"


def _looper(learner: DelayedSAC | AutogradDelayedSAC | PlainDelayedSAC, replay: ReplayBuffer) -> Callable[[int], None]:
    def run(k: int) -> None:
        for _ in range(k):
            learner.update(replay.sample(BATCH))

    return run


def _contenders(
    width: int, layout: ObsLayout, replay: ReplayBuffer, args: argparse.Namespace
) -> tuple[dict[str, Callable[[int], None]], str]:
    """The timed update loops of one width, and a note on SB3."""
    net_cfg = NetworkConfig(hidden_units=width)
    contenders = {
        "plain": _looper(PlainDelayedSAC(width), replay),
        "tuned-autograd": _looper(AutogradDelayedSAC(layout, net_cfg, SACConfig(impl="autograd"), seed=0), replay),
        "fused": _looper(DelayedSAC(layout, net_cfg, SACConfig(), seed=0), replay),
    }
    if args.compile:
        comp = _looper(DelayedSAC(layout, net_cfg, SACConfig(), seed=0, compile=True), replay)
        t0 = time.perf_counter()
        comp(4)
        print(f"  compile warm-up: {time.perf_counter() - t0:.1f} s")
        contenders["fused+compile"] = comp
    sb3_note = "sb3 skipped (--no-sb3)"
    if not args.no_sb3:
        sb3, sb3_note = _sb3_updater(width, replay)
        if sb3 is not None:
            contenders["sb3"] = sb3
    return contenders, sb3_note


def _time(contenders: dict[str, Callable[[int], None]], updates: int, rounds: int) -> dict[str, list[float]]:
    """Updates/s of every contender per round, the contenders interleaved."""
    rates: dict[str, list[float]] = {k: [] for k in contenders}
    for fn in contenders.values():  # warm-up: allocator, lazy init
        fn(20)
    for _ in range(rounds):
        for name, fn in contenders.items():
            t0 = time.perf_counter()
            fn(updates)
            rates[name].append(updates / (time.perf_counter() - t0))
    return rates


def _report(width: int, rates: dict[str, list[float]], note: str) -> None:
    med = {k: statistics.median(v) for k, v in rates.items()}
    best = max(BASELINES, key=lambda k: med[k])
    print(f"width {width}, batch {BATCH}: {note}")
    for name, r in med.items():
        spread = f"{min(rates[name]):.0f}-{max(rates[name]):.0f}"
        print(f"  {name:15s} {r:8.0f} updates/s  (rounds {spread})  {r / med[best]:.2f}x {best}")
    for name in ("fused", "fused+compile"):
        if name in med:
            others = ", ".join(f"{med[name] / med[b]:.2f}x {b}" for b in BASELINES if b != best)
            print(f"  {name} / {best}: {med[name] / med[best]:.2f}x  (stronger baseline; {others})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=300, help="updates per contender per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--widths", type=int, nargs="+", default=[100, 256])
    ap.add_argument("--compile", action="store_true", help="also time DelayedSAC(compile=True)")
    ap.add_argument("--no-sb3", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    layout = ObsLayout(30, 5.0, 10.0, 0.5, np.pi / 2)
    replay = ReplayBuffer(OBS, ACT, 20_000, seed=0)
    n = 20_000
    obs = rng.uniform(0, 1, (n, OBS)).astype(np.float32) * layout.upper_limits()
    replay.add_batch(obs, rng.uniform(-1, 1, (n, ACT)), rng.normal(size=n), np.roll(obs, 1, 0), rng.random(n) < 0.05)
    print("machine:", _machine())
    for width in args.widths:
        contenders, note = _contenders(width, layout, replay, args)
        _report(width, _time(contenders, args.updates, args.rounds), note)
    print("machine:", _machine())


if __name__ == "__main__":
    main()
