"""A learner, actors and an evaluator wired together in one process over real zenoh.

Three or more threads, one real zenoh session each on loopback (the learner's
is the router), no subprocess: what test_smoke.py, test_ddpg_sg_smoke.py and
test_stages.py share::

    with InProcessFleet(cfg, paths, endpoint, actors=("a0", "a1")) as fleet:
        fleet.run(timeout_s=120)            # until the learner's budget is spent
        resumed = fleet.learner_again()     # a second learner on the same router
    fleet.assert_all_succeeded()
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Sequence
from types import TracebackType

from scenaug.actors.evaluation.evaluator import EvaluatorService
from scenaug.actors.service import ActorService
from scenaug.common.config.sections import Config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.learner.service import LearnerService


class InProcessFleet:
    def __init__(
        self, cfg: Config, paths: RunPaths, endpoint: str, actors: Sequence[str] = ("a0",), evaluator: bool = True
    ) -> None:
        self.cfg, self.paths, self.endpoint = cfg, paths, endpoint
        self.actor_ids, self.with_evaluator = tuple(actors), evaluator
        self.stop = threading.Event()
        self.results: dict[str, Status | BaseException] = {}
        self._stack = contextlib.ExitStack()

    def _client(self) -> ZenohTransport:
        return self._stack.enter_context(ZenohTransport.open("client", connect=[self.endpoint], connect_timeout_s=10))

    def __enter__(self) -> InProcessFleet:
        self.router = self._stack.enter_context(ZenohTransport.open("router", [self.endpoint]))
        run_id = self.paths.run_id
        self.learner = LearnerService(self.cfg, self.paths, self.router, resume=False)
        self.actors = [
            ActorService(self.cfg, run_id, ident, self._client(), summary_dir=self.paths.root / "actors")
            for ident in self.actor_ids
        ]
        self.evaluator = EvaluatorService(self.cfg, run_id, self._client()) if self.with_evaluator else None
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop.set()
        self._stack.close()

    def _role(self, name: str, body: Callable[[], Status]) -> threading.Thread:
        def target() -> None:
            try:
                self.results[name] = body()
            except BaseException as err:  # reported by assert_all_succeeded
                self.results[name] = err
                self.stop.set()

        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        return thread

    def run(self, timeout_s: float = 120.0) -> None:
        """Start every role, wait for the learner to finish its budget, then stop the rest."""
        threads = []
        if self.evaluator is not None:
            evaluator = self.evaluator
            threads.append(self._role("evaluator", lambda: evaluator.run(self.stop)))
        for actor in self.actors:
            threads.append(self._role(actor.actor_id, lambda a=actor: a.run(self.stop)))  # type: ignore[misc]
        learner = self._role("learner", lambda: self.learner.run(self.stop))
        learner.join(timeout=timeout_s)
        self.stop.set()
        for thread in [*threads, learner]:
            thread.join(timeout=10)

    def learner_again(self) -> LearnerService:
        """A learner resumed from the run's checkpoint, on the same router."""
        return LearnerService(self.cfg, self.paths, self.router, resume=True)

    def assert_all_succeeded(self) -> None:
        roles = ["learner", *self.actor_ids, *(["evaluator"] if self.evaluator is not None else [])]
        assert self.results == dict.fromkeys(roles, Status.SUCCESS), self.results
