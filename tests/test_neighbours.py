"""Spatial query and row slots: every pair tested and the k-d tree find exactly the brute-force pairs; slots
persist."""

from __future__ import annotations

import numpy as np
import pytest

from hmas_mj.control.neighbours import NeighbourRows


def _layers(n_a: int, n_b: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Safe-distance tables of two layers (a: 0..n_a-1, b: the rest) and k obstacles of layer a."""
    n = n_a + n_b
    D = np.full((n, n), np.nan)
    D[:n_a, :n_a] = 2.0
    D[n_a:, n_a:] = 3.0
    np.fill_diagonal(D, np.nan)
    Do = np.full((n, k), np.nan)
    Do[:n_a] = 4.0
    return D, Do


def _brute(p: np.ndarray, ob: np.ndarray, D: np.ndarray, Do: np.ndarray, r: float) -> set[tuple[int, int]]:
    n = p.shape[0]
    out = set()
    for i in range(n):
        for j in range(n):
            if np.isfinite(D[i, j]) and np.sum((p[i] - p[j]) ** 2) <= r * r:
                out.add((i, j))
        for k in range(ob.shape[0]):
            if np.isfinite(Do[i, k]) and np.sum((p[i] - ob[k]) ** 2) <= r * r:
                out.add((i, n + k))
    return out


@pytest.mark.parametrize("sizes", [(30, 25), (10, 7), (40, 5)])
@pytest.mark.parametrize("tree_above", [None, 20])  # every pair tested / layers over 20 agents by k-d tree
def test_query_finds_exactly_the_pairs_in_range(
    sizes: tuple[int, int], tree_above: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The rows in range, both ways of finding them: exactly the brute-force set, sorted by (agent,
    other), the same arrays either way."""
    from hmas_mj.control import neighbours

    rng = np.random.default_rng(3)
    D, Do = _layers(*sizes, 4)
    plain = NeighbourRows(D, Do, radius=6.0, max_rows=200)
    if tree_above is not None:
        monkeypatch.setattr(neighbours, "BRUTE_FORCE_LAYER", tree_above)
    nb = NeighbourRows(D, Do, radius=6.0, max_rows=200)
    assert nb.untreed == (tree_above is None or max(sizes) <= tree_above)
    for _ in range(5):
        p = rng.uniform(-20, 20, size=(sum(sizes), 2))
        ob = rng.uniform(-20, 20, size=(4, 2))
        c, ref = nb.query(p, ob), plain.query(p, ob)
        got = set(zip(c.agent.tolist(), c.other.tolist(), strict=True))
        assert got == _brute(p, ob, D, Do, 6.0)
        keys = c.agent * (sum(sizes) + 4) + c.other
        assert np.all(np.diff(keys) > 0)  # sorted by (agent, other)
        for x, y in ((c.agent, ref.agent), (c.other, ref.other), (c.entering, ref.entering)):
            assert np.array_equal(x, y)
        nb.assign(c.agent, c.other, np.zeros(c.agent.size))


def test_a_body_keeps_its_slot_while_in_range_and_freed_slots_are_reused() -> None:
    D, Do = _layers(3, 0, 0)
    nb = NeighbourRows(D, Do, radius=5.0, max_rows=8)
    p = np.array([[0.0, 0.0], [3.0, 0.0], [30.0, 0.0]])
    none = np.zeros((0, 2))
    c = nb.query(p, none)
    keep, slot = nb.assign(c.agent, c.other, np.zeros(c.agent.size))
    first = dict(zip(zip(c.agent.tolist(), c.other.tolist(), strict=True), slot.tolist(), strict=True))
    assert first == {(0, 1): 0, (1, 0): 0} and c.entering.all()
    p[2] = [0.0, 4.0]  # agent 2 comes near both
    c = nb.query(p, none)
    assert c.entering.tolist() == [(a, o) in {(0, 2), (1, 2), (2, 0), (2, 1)} for a, o in
                                   zip(c.agent.tolist(), c.other.tolist(), strict=True)]  # fmt: skip
    keep, slot = nb.assign(c.agent, c.other, np.zeros(c.agent.size))
    now = dict(zip(zip(c.agent.tolist(), c.other.tolist(), strict=True), slot.tolist(), strict=True))
    assert now[(0, 1)] == 0 and now[(0, 2)] == 1 and now[(2, 0)] == 0 and now[(2, 1)] == 1
    p[1] = [-30.0, 0.0]  # agent 1 leaves: agent 0's slot 0 frees, and is taken by the next newcomer
    c = nb.query(p, none)
    keep, slot = nb.assign(c.agent, c.other, np.zeros(c.agent.size))
    now = dict(zip(zip(c.agent.tolist(), c.other.tolist(), strict=True), slot.tolist(), strict=True))
    assert now == {(0, 2): 1, (2, 0): 0}
    assert not nb.used[0, 0] and nb.used[0, 1]


def test_more_bodies_than_slots_keeps_the_smallest_h() -> None:
    D, Do = _layers(5, 0, 0)
    nb = NeighbourRows(D, Do, radius=50.0, max_rows=2)
    assert nb.capacity.tolist() == [2] * 5
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    c = nb.query(p, np.zeros((0, 2)))
    h = np.sum((p[c.agent] - p[c.other]) ** 2, axis=1) - 4.0
    keep, slot = nb.assign(c.agent, c.other, h)
    kept = {(a, o) for a, o in zip(c.agent[keep].tolist(), c.other[keep].tolist(), strict=True)}
    assert {o for a, o in kept if a == 0} == {1, 2}  # agent 0's two nearest
    assert {o for a, o in kept if a == 2} == {1, 3}
    assert nb.dropped == 20 - 10 and np.all(slot < 2)


def test_a_dropped_row_is_not_entering_again_while_it_stays_in_range() -> None:
    D, Do = _layers(4, 0, 0)
    nb = NeighbourRows(D, Do, radius=50.0, max_rows=1)
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    c = nb.query(p, np.zeros((0, 2)))
    assert c.entering.all()
    h = np.sum((p[c.agent] - p[c.other]) ** 2, axis=1)
    nb.assign(c.agent, c.other, h)
    assert nb.dropped > 0
    again = nb.query(p, np.zeros((0, 2)))  # same bodies in range, some without a slot
    assert not again.entering.any()
