"""UnackedBuffer (actors/unacked.py): what an actor keeps until the learner has it on disk."""

from __future__ import annotations

import numpy as np
import pytest

from scenaug.actors.unacked import UnackedBuffer
from scenaug.common.wire.columns import TransitionColumns

OBS, ACT = 34, 2


def rows(start: int, n: int) -> TransitionColumns:
    """n transitions numbered start.. (the number is in episode_id)."""
    z = np.zeros(n)
    return TransitionColumns.of(
        episode_id=np.arange(start, start + n), step=z, rho=z + 1, policy_version=z - 1, observation=np.zeros((n, OBS)),
        action=np.zeros((n, ACT)), reward=z, next_observation=np.zeros((n, OBS)), terminal=z, truncated=z, controller=z,
    )  # fmt: skip


def filled(sizes: list[int], max_rows: int = 100) -> UnackedBuffer:
    held, seq = UnackedBuffer(max_rows), 0
    for k, n in enumerate(sizes):
        held.push(seq, f"g{k}", rows(seq, n))
        seq += n
    return held


def resend(held: UnackedBuffer, position: int, batch: int) -> list[tuple[int, str, list[int]]]:
    """What a resend from ``position`` publishes, batch by batch: (first_seq, generation, numbers)."""
    out = []
    while position < held.end:
        generation, cols = held.slice(position, batch)
        out.append((position, generation, cols.episode_id.tolist()))
        position += cols.count
    return out


def test_a_resend_goes_in_order_in_the_batches_sent_never_mixing_generations() -> None:
    held = filled([4, 4, 2, 4])
    assert resend(held, 0, 4) == [
        (0, "g0", [0, 1, 2, 3]), (4, "g1", [4, 5, 6, 7]), (8, "g2", [8, 9]), (10, "g3", [10, 11, 12, 13])]  # fmt: skip
    # From inside a batch, and in smaller batches than were sent.
    assert resend(held, 5, 2) == [
        (5, "g1", [5, 6]), (7, "g1", [7]), (8, "g2", [8, 9]), (10, "g3", [10, 11]), (12, "g3", [12, 13])]  # fmt: skip


def test_release_lets_go_of_acknowledged_rows_only() -> None:
    held = filled([4, 4, 4])
    assert held.release(6) == 6 and (held.start, held.end, held.rows) == (6, 12, 6)
    assert resend(held, 6, 4)[0] == (6, "g1", [6, 7])  # the acknowledged head of a batch is gone
    assert held.release(6) == 0 and held.release(3) == 0  # acknowledgements never go back
    assert held.release(99) == 6 and held.rows == 0  # never beyond what was sent
    with pytest.raises(AssertionError):
        held.slice(12, 4)


def test_the_bound_counts_what_is_held_after_the_acknowledgement() -> None:
    held = filled([4, 4], max_rows=10)
    assert held.has_room(2, acked=0) and not held.has_room(3, acked=0)
    assert held.has_room(7, acked=5)  # 3 held after 5, + 7 = 10
    assert held.has_room(10, acked=50) and not held.has_room(11, acked=50)  # an ack beyond counts as all
    with pytest.raises(ValueError, match="max_rows must be > 0"):
        UnackedBuffer(0)
