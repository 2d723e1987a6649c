"""Which barrier rows each agent has this step: bodies within its sensing radius.

Each agent's QP has a fixed number of barrier slots (``capacity``), so its ProxSuite object is allocated
once. A body (a same-layer agent or an obstacle of a concerning layer) that comes within the sensing
radius takes the agent's lowest free slot and keeps it while it stays in range: a row keeps its place in
the QP from step to step. When more bodies are in range than the agent
has slots, the rows with the smallest barrier values h are kept and the others dropped for that step
(counted in ``dropped``); with the default capacity a six-agent team never drops a row. (h ranks by
distance alone: a fast body just inside the radius can lose its slot to slow near ones; keep the
capacity above the number of bodies in range.)

A layer of at most ``BRUTE_FORCE_LAYER`` agents tests every pair's distance in the compiled range query
(:func:`hmas_mj.control.row_kernel.in_range`): O(N^2) tests, about 2 ns each, which at 128 agents a layer
cost less than building scipy's ``cKDTree`` each step (the 256-agent swarm's two layers: about 0.9 against
1.6 ms a step for the whole row assembly, in one process). A larger layer builds the tree, O(N log N) a
step, so that its work grows with the neighbours in range rather than with the square of its size. Both
give the same rows in the same order: the tree's pairs (a hair wider than the radius) go through the same
exact distance test, and the rows are sorted by (agent, other). The slot table is an N x (N + K) array of
small integers: 0.3 MB at 256 agents.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from hmas_mj.control.row_kernel import in_range, unchanged_slots


@dataclass
class Candidates:
    """This step's rows in range: agent i, other body o (agents 0..N-1, obstacles N..N+K-1)."""

    agent: np.ndarray
    other: np.ndarray
    entering: np.ndarray  # bool: the body was not in range at the previous step


BRUTE_FORCE_LAYER = 256  # layers up to this size test all pairs instead of building a k-d tree


class NeighbourRows:
    """Spatial query and persistent row slots for N agents and K obstacles.

    Args:
        safe: (N, N) safe distances [m], NaN where no barrier applies (other layer, diagonal).
        obstacle_safe: (N, K) agent-obstacle safe distances [m], NaN where the layer does not concern it.
        radius: sensing radius [m]: a body is in range when |p_i - p_o| <= radius.
        max_rows: most barrier rows an agent's QP holds.
    """

    def __init__(self, safe: np.ndarray, obstacle_safe: np.ndarray, radius: float, max_rows: int):
        n, k = obstacle_safe.shape[0], obstacle_safe.shape[1]
        self.n, self.k = n, k
        self.radius = float(radius)
        pairs = np.isfinite(safe)
        concerned = np.isfinite(obstacle_safe)
        self.candidates = pairs.sum(axis=1) + concerned.sum(axis=1)  # (N,) bodies that could be in range
        self.capacity = np.minimum(self.candidates, max_rows).astype(int)
        # Layers: agents whose pair matrix rows match are checked among themselves (one tree each).
        self.layers = []
        seen = np.zeros(n, bool)
        for i in range(n):
            if seen[i] or not pairs[i].any():
                continue
            members = np.nonzero(pairs[i])[0]
            members = np.union1d(members, [i])
            seen[members] = True
            self.layers.append(members)
        # Small layers: every pair's distance in one array operation beats building a tree each step.
        self._pairs = []
        for members in self.layers:
            if members.size <= BRUTE_FORCE_LAYER:
                a, b = np.nonzero(pairs[np.ix_(members, members)])
                self._pairs.append((members[a], members[b]))
        self._pair_i = np.concatenate([a for a, _ in self._pairs]) if self._pairs else np.zeros(0, np.int64)
        self._pair_o = np.concatenate([b for _, b in self._pairs]) if self._pairs else np.zeros(0, np.int64)
        self._tree_layers = [m for m in self.layers if m.size > BRUTE_FORCE_LAYER]
        self.obs_i, self.obs_k = np.nonzero(concerned)
        self.slot = np.full((n, n + k), -1, dtype=np.int32)  # slot of (agent, body), -1: none
        self.used = np.zeros((n, max(1, int(self.capacity.max(initial=0)))), dtype=bool)
        self.prev_agent = np.zeros(0, dtype=int)  # rows kept (with a slot) at the previous step
        self.prev_other = np.zeros(0, dtype=int)
        self._seen = np.zeros((n, n + k), dtype=bool)  # in range at the previous query
        self._q_agent = np.zeros(0, dtype=int)
        self._q_other = np.zeros(0, dtype=int)
        self.dropped = 0  # rows left out because an agent had more bodies in range than slots
        self._r2 = self.radius**2
        self.untreed = not self._tree_layers  # every pair checked directly (no k-d tree)
        self.most_candidates = self._pair_i.size + self.obs_i.size  # rows a query can give without trees
        self._all_kept = np.ones(0, dtype=bool)  # (read-only) the usual step's kept mask, grown as needed

    def query(self, p: np.ndarray, obstacles: np.ndarray) -> Candidates:
        """Rows in range for agent positions p (N, 2) and obstacle positions (K, 2), UAV/UGV order kept
        by the caller. Sorted by (agent, other); "entering" = not in range at the previous query (whether
        or not the row then had a slot: a row dropped for want of slots has not just come into range)."""
        pair_i, pair_o = self._pair_i, self._pair_o
        if self._tree_layers:
            ai, oi = [pair_i], [pair_o]
            for members in self._tree_layers:
                tree = cKDTree(p[members])
                # A hair wider than the radius, then the exact test every other part of the controller uses.
                pr = tree.query_pairs(self.radius * (1 + 1e-9), output_type="ndarray")
                if pr.size:
                    a, b = members[pr[:, 0]], members[pr[:, 1]]
                    ai += [a, b]
                    oi += [b, a]
            pair_i, pair_o = np.concatenate(ai), np.concatenate(oi)
        agent, other, entering = in_range(
            p, obstacles, pair_i, pair_o, self.obs_i, self.obs_k, self._r2, self.n, self._seen,
            (self._q_agent, self._q_other),
        )  # fmt: skip
        self.queried(agent, other)
        return Candidates(agent, other, entering)

    def query_args(self) -> tuple:
        """:meth:`query`'s state as :func:`hmas_mj.control.row_kernel.in_range` takes it (no trees)."""
        return (self._pair_i, self._pair_o, self.obs_i, self.obs_k, self._r2, self._seen,
                (self._q_agent, self._q_other))  # fmt: skip

    def queried(self, agent: np.ndarray, other: np.ndarray) -> None:
        """Keep a query's rows (the next query's "previous")."""
        self._q_agent, self._q_other = agent, other

    def slot_args(self) -> tuple:
        """:meth:`assign`'s state as :func:`hmas_mj.control.row_kernel.unchanged_slots` takes it."""
        return self.prev_agent, self.prev_other, self.slot, self.capacity

    def assign(self, agent: np.ndarray, other: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slots for this step's rows (any order); returns (kept mask, slot per kept row).

        Rows of an agent beyond its capacity are dropped, the largest h first. The usual step's mask is
        a read-only view of a kept buffer.
        """
        slots = unchanged_slots(agent, other, self.prev_agent, self.prev_other, self.slot, self.capacity)
        if slots is not None:  # the usual step: nobody came or went
            if self._all_kept.size < agent.size:
                self._all_kept = np.ones(2 * agent.size, dtype=bool)
                self._all_kept.flags.writeable = False
            return self._all_kept[: agent.size], slots
        keep = np.ones(agent.size, bool)
        counts = np.bincount(agent, minlength=self.n)
        over = np.nonzero(counts > self.capacity)[0]
        for i in over:  # rare: only when more bodies are in range than the QP has rows
            rows = np.nonzero(agent == i)[0]
            worst = rows[np.argsort(h[rows], kind="stable")[self.capacity[i] :]]
            keep[worst] = False
            self.dropped += worst.size
        agent, other = agent[keep], other[keep]
        if np.array_equal(agent, self.prev_agent) and np.array_equal(other, self.prev_other):
            return keep, self.slot[agent, other].astype(int)  # the usual step: nobody came or went
        # Release the slots of bodies that left range (or were dropped).
        now = np.zeros((self.n, self.n + self.k), dtype=bool) if self.prev_agent.size else None
        if now is not None:
            now[agent, other] = True
            gone = ~now[self.prev_agent, self.prev_other]
            ga, go = self.prev_agent[gone], self.prev_other[gone]
            self.used[ga, self.slot[ga, go]] = False
            self.slot[ga, go] = -1
        new = self.slot[agent, other] < 0
        if np.count_nonzero(new):
            na, no = agent[new], other[new]
            # The k-th new row of an agent (in the order given) takes its k-th free slot.
            order = np.argsort(na, kind="stable")
            sa = na[order]
            rank = np.empty(na.size, dtype=int)
            rank[order] = np.arange(na.size) - np.searchsorted(sa, sa)
            free = np.argsort(self.used[na], axis=1, kind="stable")  # free slots first, in order
            slots = free[np.arange(na.size), rank]
            self.slot[na, no] = slots
            self.used[na, slots] = True
        self.prev_agent, self.prev_other = agent, other
        return keep, self.slot[agent, other].astype(int)
