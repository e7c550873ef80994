"""vsa_arm_bringup.graph.GraphSettle: when a discovered graph counts as complete.

Pins the rule (pure, times given): a consistent snapshot is final only after
``max(floor, ratio * time to its last change)`` without change; every change
restarts the wait, and a slow discovery makes the wait longer; an
inconsistent snapshot (endpoints without node names, nodes without endpoints)
is never final, however long it stays.
"""

import pytest

from vsa_arm_bringup.graph import GraphSettle, GraphState

FLOOR = 3.0


def settles_at(settle, snapshot, t0, step=0.01, until=100.0, consistent=True):
    """First time >= t0 at which the unchanged snapshot counts as settled (or None)."""
    t = t0
    while t <= until:
        if settle.update(t, snapshot, consistent):
            return t
        t += step
    return None


def test_an_unchanged_graph_settles_after_the_floor():
    settle = GraphSettle(start=0.0, floor=FLOOR, ratio=1.0)
    assert settles_at(settle, 'a', 0.0) == pytest.approx(FLOOR, abs=0.011)


def test_a_change_restarts_the_wait_and_slow_discovery_waits_longer():
    settle = GraphSettle(start=0.0, floor=FLOOR, ratio=1.0)
    assert not settle.update(0.0, 'a')
    assert not settle.update(2.9, 'a')
    assert not settle.update(5.0, 'b')          # a late arrival, 5 s into discovery
    assert settle.quiet_needed() == pytest.approx(5.0)
    assert settles_at(settle, 'b', 5.0) == pytest.approx(10.0, abs=0.011)


def test_the_ratio_scales_the_wait_with_the_time_discovery_took():
    settle = GraphSettle(start=1.0, floor=1.0, ratio=0.5)
    settle.update(1.0, 'a')
    settle.update(9.0, 'b')                      # 8 s after the start
    assert settle.quiet_needed() == pytest.approx(4.0)
    assert settles_at(settle, 'b', 9.0) == pytest.approx(13.0, abs=0.011)


def test_an_inconsistent_graph_never_settles():
    settle = GraphSettle(start=0.0, floor=FLOOR)
    assert settles_at(settle, 'a', 0.0, step=0.5, consistent=False) is None


def test_graph_state_consistency():
    base = dict(nodes=('/a',), topics=(), endpoints=3)
    assert GraphState(unnamed=0, silent=(), **base).consistent
    assert not GraphState(unnamed=1, silent=(), **base).consistent
    assert not GraphState(unnamed=0, silent=('/a',), **base).consistent
