"""Fuzz what the learner and the actors receive for N seconds; report execs, crashes and rejection reasons.

    .venv/bin/python bench/fuzz_wire.py --seconds 60                  # atheris if installed, else seeded
    .venv/bin/python bench/fuzz_wire.py --seconds 60 --engine seeded --seed 3

Every input goes through the real receive path: ``Codec.decode`` as each of the
message types (wirefuzz.MESSAGE_TYPES), then the learner's ``Ingest.accept`` into a real
ReplayBuffer, with the invariants of tests/ingestfuzz.py checked after every
payload (accepted + rejected = offered, each rejection counted once with its
reason, replay rows finite, done in {0, 1}, actions in [-1, 1]). A *crash* is any
other exception, a failed invariant, or a rejection of reason ``internal``; it is
counted, its input is written to ``--crash-dir``, and the run goes on.

* ``atheris`` (``pip install atheris``, in the ``bench`` extra): coverage-guided
  libFuzzer over payload bytes. scenaug's modules are instrumented; the corpus
  starts from valid encodings of every message type, and the custom mutator
  alternates libFuzzer's byte mutations with the structured edits of
  tests/wireedits.py (so a mutated message still reaches the validators).
* ``seeded``: the seeded loop of the test suite, for N seconds: the IngestRig's
  step mix (resends, gaps, credit, fingerprints, edits) and the edits of every type.

Not collected by pytest (bench/ is outside its testpaths); the figures go in the report.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]  # machine.py; the fuzz engines (tests/wire*.py)
TARGETS = ["scenaug.common.wire", "scenaug.learner.fleet.ingest", "scenaug.learner.replay.uniform", "scenaug.learner.fleet.credit"]


class Tally:
    """What one run saw: executions, crashes (with their inputs kept), rejection reasons."""

    def __init__(self, seconds: float, crash_dir: Path) -> None:
        self.seconds = seconds
        self.started = time.monotonic()
        self.crash_dir = crash_dir
        self.execs = 0
        self.first_exec: float | None = None
        """When fuzzing proper began (after imports and, for atheris, loading the corpus)."""
        self.crashes: Counter[str] = Counter()
        self.decode: Counter[str] = Counter()
        self.ingest: Counter[str] = Counter()

    def over(self) -> bool:
        """Whether ``seconds`` of fuzzing have passed (imports and setup do not count)."""
        return self.first_exec is not None and time.monotonic() >= self.first_exec + self.seconds

    def crash(self, data: bytes, exc: BaseException) -> None:
        line = traceback.format_exception_only(type(exc), exc)[-1].strip()[:160]
        self.crashes[line] += 1
        self.crash_dir.mkdir(parents=True, exist_ok=True)
        (self.crash_dir / f"crash-{hashlib.sha1(data).hexdigest()[:16]}").write_bytes(data)

    def report(self, engine: str, rig: Any) -> None:
        from machine import machine_line

        now = time.monotonic()
        wall, fuzzing = now - self.started, now - (self.first_exec or now)
        print(f"fuzz_wire ({engine}), {wall:.1f} s | {machine_line('msgpack', 'numpy', 'atheris')}")
        rate = self.execs / fuzzing if fuzzing > 0 else 0.0
        print(f"execs: {self.execs} in {fuzzing:.1f} s ({rate:.0f}/s); payloads offered to ingest: {rig.offered}, "
              f"accepted {rig.accepted}, rejected {rig.ingest.rejections.total}")  # fmt: skip
        print(f"crashes: {sum(self.crashes.values())}" + "".join(f"\n  {n} x {c}" for c, n in self.crashes.items()))
        if self.crashes:
            print(f"  inputs in {self.crash_dir}")
        print("ingest rejections by reason: " + _counts(rig.ingest.rejections.by_reason()))
        print("decode outcomes by reason (every type): " + _counts(self.decode))


def _counts(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or "none"


def one_input(data: bytes, tally: Tally, rig: Any) -> None:
    """Decode ``data`` as every message type, then offer it to the learner's ingest (sender "a0",
    the actor the corpus batches name); everything but a counted rejection is a crash."""
    from wirefuzz import MESSAGE_TYPES, receive

    tally.execs += 1
    tally.first_exec = tally.first_exec or time.monotonic()
    try:
        for cls in MESSAGE_TYPES:
            tally.decode[receive(data, cls, None, "atheris") or "accepted"] += 1
        rig.offer("a0", data, None, "atheris")
    except Exception as exc:  # noqa: BLE001 - a fuzzer counts every crash and goes on
        tally.crash(data, exc)


def run_seeded(seed: int, tally: Tally) -> Any:
    """The test suite's seeded loops for ``seconds``: rig steps and decode edits, interleaved."""
    from ingestfuzz import IngestRig
    from wireedits import mutate_tree
    from wirefuzz import CODEC, MESSAGE_TYPES, corpus, decoded, derive_rng, mutate_bytes, packed, receive, valid_message

    rig = IngestRig(seed)
    rng, others = derive_rng(seed, "fuzz", "bench"), corpus(seed)
    tally.first_exec = time.monotonic()
    while not tally.over():
        for _ in range(50):
            before = rig.offered
            try:
                rig.run(rig.offered + 1)
            except Exception as exc:  # noqa: BLE001
                tally.crash(b"(seeded ingest step)", exc)
            tally.execs += rig.offered - before
        for cls in MESSAGE_TYPES:
            payload = CODEC.encode(valid_message(rng, cls))
            body = decoded(payload)
            name, expect = mutate_tree(rng, body, cls)
            for data, want in ((packed(body), expect), (mutate_bytes(rng, payload, others), None)):
                tally.execs += 1
                try:
                    tally.decode[receive(data, cls, want, name) or "accepted"] += 1
                except Exception as exc:  # noqa: BLE001
                    tally.crash(data, exc)
    return rig


def run_atheris(seed: int, tally: Tally, seconds: float) -> None:
    """libFuzzer for ``seconds`` (a backstop of twice that in -max_total_time); reports and exits from
    inside the loop, since atheris.Fuzz never returns."""
    import atheris

    with atheris.instrument_imports(include=TARGETS):
        import scenaug.common.wire.codec  # noqa: F401 - instrumented here, used through the engines
        import scenaug.learner.fleet.ingest  # noqa: F401
    import numpy as np
    from ingestfuzz import IngestRig
    from wireedits import mutate_tree
    from wirefuzz import MESSAGE_TYPES, corpus, decoded, packed

    rig = IngestRig(seed)
    by_name = {cls.__name__: cls for cls in MESSAGE_TYPES}
    seeds = Path(tempfile.mkdtemp(prefix="fuzz_wire_corpus_"))
    for i, payload in enumerate(corpus(seed, per_type=8)):
        (seeds / f"seed-{i:03d}").write_bytes(payload)

    def test_one(data: bytes) -> None:
        if tally.over():
            tally.report("atheris", rig)
            sys.stdout.flush()
            shutil.rmtree(seeds, ignore_errors=True)  # the corpus libFuzzer grew: a run's scratch
            os._exit(1 if tally.crashes else 0)
        one_input(data, tally, rig)

    def mutate(data: bytes, max_size: int, mseed: int) -> bytes:
        """Half libFuzzer's byte mutations, half a structured edit of the decoded message."""
        rng = np.random.default_rng(mseed)
        if rng.random() < 0.5:
            return bytes(atheris.Mutate(data, max_size))
        try:
            body = decoded(data)
            cls = by_name[body["type"]]
            mutate_tree(rng, body, cls)
            return packed(body)[:max_size]
        except Exception:  # noqa: BLE001 - not a message we can edit: mutate its bytes
            return bytes(atheris.Mutate(data, max_size))

    argv = [sys.argv[0], f"-max_total_time={2 * int(seconds) + 60}", "-max_len=20000", f"-seed={seed + 1}",
            "-rss_limit_mb=4096", str(seeds)]  # fmt: skip
    atheris.Setup(argv, test_one, custom_mutator=mutate)
    atheris.Fuzz()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--engine", choices=["auto", "atheris", "seeded"], default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--crash-dir", type=Path, default=Path("runs/fuzz_wire_crashes"))
    args = ap.parse_args()
    engine = args.engine
    if engine != "seeded":
        try:
            import atheris  # noqa: F401
        except ImportError:
            if engine == "atheris":
                raise SystemExit("atheris is not installed: .venv/bin/pip install atheris (or --engine seeded)")
            print("atheris is not installed (.venv/bin/pip install atheris): running the seeded loop")
            engine = "seeded"
        else:
            engine = "atheris"
    import logging

    logging.disable(logging.WARNING)  # the rejection counter warns once per (sender, reason): noise here
    tally = Tally(args.seconds, args.crash_dir)
    if engine == "atheris":
        run_atheris(args.seed, tally, args.seconds)
    rig = run_seeded(args.seed, tally)
    tally.report("seeded", rig)
    raise SystemExit(1 if tally.crashes else 0)


if __name__ == "__main__":
    main()
