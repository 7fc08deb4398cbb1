"""Soak: the real learner, 2 actors and the evaluator under training load for N minutes.

    .venv/bin/python bench/soak.py [--minutes 60] [--sample-s 30] [--settle-s 120] [--rerun save|off]
                                   [--fast-warmup] [--keep] [--set section.key=value ...]

A ``make run`` fleet (``--config sac_saug``, no budget) as real processes over
real zenoh on a free loopback port (bench/scaling.py's ``Fleet``). The clock
starts once training has begun and ``--settle-s`` more have passed (the
"after warm-up" point: by then the learner has written its first checkpoint and
the evaluator has scored once, both one-off allocations); the soak then runs
``--minutes`` and reports, with the load average beside every figure (it
explains most of the spread on a shared box):

* RSS, open file descriptors and threads of every process (psutil), after
  warm-up and at the end. The learner's replay is a lazily touched ring
  buffer (``learner/replay/uniform.py``), so its RSS grows by one row per transition
  until the buffer is full; the learner's growth is also shown net of that
  (rows added x bytes per row). Target: growth < 5 %. With ``--rerun save``
  (``make run``'s sink) each process also grows with what it has written to its
  ``.rrd``, 0.7 to 0.8 byte per byte, outside Python's heap (rerun's SDK, cf.
  rerun-io/rerun#12623): ``--rerun off`` isolates scenaug's own memory.
* Sent against accepted transitions per actor: from the stats every sample
  (the difference is what is in flight), and exactly from the actors' and the
  learner's summaries after an orderly stop (actors first). Target: equal.
* The UTD ratio over time: learner updates / accepted transitions over each
  sample interval, and the learner's own cumulative ``learner/utd_ratio``.
* Weight-broadcast latency under load: every (actor, version) sample the
  learner measured, publish call to the actor's load (``learner/broadcast_latency_ms``
  rows of ``metrics.csv``), p50 / p99 / max over the soak and per interval.

Nothing here is a test: speed and memory depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scaling import Fleet  # a sibling script, not a package
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import load_config

LATENCY = "learner/broadcast_latency_ms"
WARMUP_TIMEOUT_S = 900.0


@dataclass(frozen=True)
class ProcSample:
    rss_mb: float
    fds: int
    threads: int


def proc_sample(pid: int) -> ProcSample:
    """RSS, descriptors and threads of one child and its descendants (if any)."""
    procs = [psutil.Process(pid)]
    procs += procs[0].children(recursive=True)
    rss = fds = threads = 0
    for p in procs:
        with p.oneshot():
            rss += p.memory_info().rss
            fds += p.num_fds()
            threads += p.num_threads()
    return ProcSample(rss / 2**20, fds, threads)


@dataclass
class Sample:
    """One look at the fleet: per-process figures and the learner's and actors' counters."""

    wall: float
    procs: dict[str, ProcSample]
    learner: dict[str, Any]
    actors: dict[str, dict[str, Any]]


def take_sample(fleet: Fleet) -> Sample:
    procs = {name: proc_sample(p.pid) for name, p in zip(fleet.names, fleet.procs)}
    actors = {a: fleet.feed.latest("actor", a) for a in fleet.actor_ids}
    return Sample(time.time(), procs, fleet.learner(), actors)


def in_flight(s: Sample) -> dict[str, tuple[int, int]]:
    """(sent, accepted) per actor incarnation, from the latest stats of each side."""
    out = {}
    for a, m in s.actors.items():
        ident = f"{a}:{m.get('actor/incarnation', '')}"
        out[a] = (int(m.get("actor/sent", 0)), int(s.learner.get(f"learner/accepted/{ident}", 0)))
    return out


def percentiles(values: list[float]) -> str:
    if not values:
        return "no samples"
    v = np.asarray(values)
    return (
        f"p50 {np.percentile(v, 50):6.1f} ms, p99 {np.percentile(v, 99):6.1f} ms, "
        f"max {v.max():6.1f} ms (n={v.size})"
    )


def latency_rows(run_root: Path) -> list[tuple[float, float]]:
    """(wall time, ms) of every broadcast-latency sample the learner logged."""
    path = run_root / "metrics.csv"
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [(float(r["wall_time"]), float(r["value"])) for r in csv.DictReader(f) if r["name"] == LATENCY]


def interval_line(prev: Sample, cur: Sample, lat: list[tuple[float, float]], t0: float) -> str:
    du = float(cur.learner.get("learner/updates", 0)) - float(prev.learner.get("learner/updates", 0))
    di = float(cur.learner.get("learner/inserted", 0)) - float(prev.learner.get("learner/inserted", 0))
    window = [ms for t, ms in lat if prev.wall <= t < cur.wall]
    rss = " ".join(f"{n} {p.rss_mb:.0f}" for n, p in cur.procs.items())
    flight = " ".join(f"{a} {s}/{acc}" for a, (s, acc) in in_flight(cur).items())
    return (
        f"t+{cur.wall - t0:6.0f} s | load {' '.join(f'{x:.2f}' for x in psutil.getloadavg())} | "
        f"UTD {du / max(1.0, di):.3f} ({du:.0f} upd / {di:.0f} ins; cumulative "
        f"{float(cur.learner.get('learner/utd_ratio', 0)):.3f}) | latency {percentiles(window)} | "
        f"RSS MB {rss} | sent/accepted {flight}"
    )


def report_utd(samples: list[Sample]) -> None:
    """UTD of every interval (updates / accepted transitions), and its range."""
    ratios = []
    for prev, cur in zip(samples, samples[1:]):
        di = float(cur.learner.get("learner/inserted", 0)) - float(prev.learner.get("learner/inserted", 0))
        du = float(cur.learner.get("learner/updates", 0)) - float(prev.learner.get("learner/updates", 0))
        if di > 0:
            ratios.append(du / di)
    if ratios:
        target = samples[-1].learner.get("learner/utd_target", "?")
        print(
            f"\n== UTD over time ({len(ratios)} intervals) ==\nper interval: min {min(ratios):.3f}, "
            f"median {float(np.median(ratios)):.3f}, max {max(ratios):.3f} (target {target}); cumulative at the end "
            f"{float(samples[-1].learner.get('learner/utd_ratio', 0)):.3f}"
        )


def row_bytes(sets: list[str]) -> int:
    """Bytes of one replay row ``[obs | act | rew | next_obs | done]`` (float32) for this config."""
    dim = ObsLayout.from_env(load_config("sac_saug", sets).env).dim
    return 4 * (2 * dim + 2 + 2)


def growth(a: float, b: float) -> str:
    return f"{(b - a) / a * 100:+.1f} %" if a else "n/a"


def report_processes(first: Sample, last: Sample, replay_row_bytes: int) -> None:
    print("\n== processes: after warm-up -> end ==")
    for name in first.procs:
        a, b = first.procs[name], last.procs[name]
        print(
            f"{name:10s} RSS {a.rss_mb:7.1f} -> {b.rss_mb:7.1f} MB ({growth(a.rss_mb, b.rss_mb)}) | "
            f"fds {a.fds} -> {b.fds} | threads {a.threads} -> {b.threads}"
        )
    rows = float(last.learner.get("learner/replay_size", 0)) - float(first.learner.get("learner/replay_size", 0))
    replay_mb = rows * replay_row_bytes / 2**20
    a, b = first.procs["learner"].rss_mb, last.procs["learner"].rss_mb
    print(
        f"learner net of replay fill: {rows:.0f} rows x {replay_row_bytes} B = {replay_mb:.1f} MB; "
        f"RSS {a:.1f} -> {b - replay_mb:.1f} MB ({growth(a, b - replay_mb)})"
    )


def report_recordings(run_root: Path) -> None:
    """Sizes of the rerun recordings (``--rerun save``), beside the processes' RSS growth."""
    files = sorted((run_root / "rerun").glob("*.rrd"))
    if files:
        sizes = " ".join(f"{f.stem} {f.stat().st_size / 2**20:.1f}" for f in files)
        print(f"rerun recordings at the end, MB: {sizes}")


def summaries(run_root: Path) -> tuple[dict[str, int], dict[str, int]]:
    """(sent per identity from the actors' summaries, accepted per identity from the learner's)."""
    sent = {}
    for path in sorted((run_root / "actors").glob("*.json")):
        s = json.loads(path.read_text())
        sent[f"{s['actor_id']}:{s['incarnation']}"] = int(s["sent"])
    learner = json.loads((run_root / "learner_summary.json").read_text())
    return sent, {k: int(v) for k, v in learner["learner/accepted_by_identity"].items()}


def report_exactly_once(run_root: Path) -> None:
    print("\n== sent vs accepted, after an orderly stop (actors first) ==")
    sent, accepted = summaries(run_root)
    for ident in sorted(set(sent) | set(accepted)):
        s, a = sent.get(ident, 0), accepted.get(ident, 0)
        print(f"{ident}: sent {s}, accepted {a}: {'equal' if s == a else f'DIFFER by {s - a}'}")


def stop_in_order(fleet: Fleet) -> None:
    """Actors first (they hand over what they hold), then the evaluator, then the learner."""
    for name in [*fleet.actor_ids, "evaluator", "learner"]:
        if name in fleet.names:
            code = fleet.stop(name)
            print(f"stopped {name}: exit {code}")


def wait_for_training(fleet: Fleet) -> None:
    fleet.feed.wait_for(
        lambda: fleet.learner().get("learner/warmup") == 0 and fleet.learner().get("learner/updates", 0) > 0,
        WARMUP_TIMEOUT_S,
        "training after the warm-up",
    )


def soak(args: argparse.Namespace) -> None:
    extra = ["--config", "sac_saug", "--rerun", args.rerun]
    for s in args.set:
        extra += ["--set", s]
    with Fleet(2, extra, evaluator=True, fast=args.fast_warmup, keep=args.keep) as fleet:
        run_root = fleet.root / fleet.run_id
        print(f"run directory {run_root}{' (kept)' if args.keep else ''}", flush=True)
        t_start = time.monotonic()
        wait_for_training(fleet)
        print(f"training after {time.monotonic() - t_start:.0f} s; settling {args.settle_s:.0f} s", flush=True)
        time.sleep(args.settle_s)
        first = prev = take_sample(fleet)
        print(f"after warm-up (first sample): load {' '.join(f'{x:.2f}' for x in psutil.getloadavg())}", flush=True)
        samples = [first]
        end = first.wall + args.minutes * 60
        while (now := time.time()) < end:
            time.sleep(min(args.sample_s, end - now))
            cur = take_sample(fleet)
            print(interval_line(prev, cur, latency_rows(run_root), first.wall), flush=True)
            samples.append(cur)
            prev = cur
        last = samples[-1]
        stop_in_order(fleet)
        report_processes(first, last, row_bytes(args.set))
        report_recordings(run_root)
        report_exactly_once(run_root)
        report_utd(samples)
        lat = [ms for t, ms in latency_rows(run_root) if first.wall <= t <= last.wall]
        print(f"\n== weight broadcast latency under load, publish -> actor load, {args.minutes:g} min ==")
        print(percentiles(lat))
        print(f"\nmachine at the end: {machine_line('eclipse-zenoh', 'torch')}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="soak length after warm-up and settling")
    parser.add_argument("--sample-s", type=float, default=30.0, help="seconds between samples")
    parser.add_argument("--settle-s", type=float, default=120.0, help="wait after training starts before the first sample")
    parser.add_argument("--rerun", choices=["save", "off"], default="save", help="monitoring sink (make run: save)")
    parser.add_argument("--fast-warmup", action="store_true", help="3 PID episodes instead of the preset's warm-up")
    parser.add_argument("--keep", action="store_true", help="keep the run directory")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = parser.parse_args()
    print(f"machine: {machine_line('eclipse-zenoh', 'torch')}")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}", flush=True)
    soak(args)


if __name__ == "__main__":
    main()
