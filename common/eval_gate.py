"""No evaluation of a policy that no update has trained.

During the PID warm-up (``warmup.pid_episodes``) the guide drives and the
learner makes no update, so the policy network is still its random
initialisation. Scoring it would print "eval at 2000 steps (0 updates)", and
its scores would enter ``best.pt``'s selection and the reported means
(:func:`scenaug.learner.selection.summarize`, the last-5 mean) as if they were
results. The serial trainer, the evaluator and the learner's eval log all ask
this one rule, so the two runtimes agree on what counts::

    if is_trained(updates):
        evaluate()
    else:
        print(WARMUP_NOTICE)   # once
"""

from __future__ import annotations

WARMUP_NOTICE = "no evaluation during the PID warm-up: the policy is untrained until the first update"
"""What a trainer or evaluator says, once, when it skips an evaluation for this reason."""


def is_trained(learner_updates: int) -> bool:
    """Whether a policy after ``learner_updates`` gradient updates is worth scoring."""
    return learner_updates > 0
