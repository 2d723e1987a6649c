"""Leader observers: each follower's estimate eta^_i of the virtual leader's state (x, y, x', y').

``true_leader`` gives every agent the exact leader state; it is the reference against which the
distributed observer (10) is compared, and what the physical layer is tested with.
"""

from __future__ import annotations

import numpy as np


class TrueLeaderObserver:
    """eta^_i = eta for every agent i (no communication involved)."""

    def __init__(self, n_agents: int):
        self.n_agents = n_agents

    def update(self, eta: np.ndarray) -> np.ndarray:
        """(N, 4) estimates given the true leader state eta (4,)."""
        return np.broadcast_to(eta, (self.n_agents, eta.shape[0])).copy()
