"""Leader observers: each follower's estimate eta^_i of the virtual leader's state (x, y, x', y').

``distributed`` is the observer (10) with the receiver's own estimate restored (errata 6):

    eta^_i' = A^eta eta^_i - k sum_j a_ij (eta^_i - m_ij),

where m_ij is the message from j as receiver i holds it (decoded, and held on loss; j = 0 the leader).

Discretisation. Messages arrive once per control step, and between arrivals a receiver lets each one
evolve with the leader model it knows, m_ij(t_k + s) = exp(A^eta s) m_ij(t_k). Then (10) is solved
exactly over the step: with d_i = sum_j a_ij, the mean message mbar_i and E = exp(A^eta dt),

    eta^_i(t_k + dt) = E (mbar_i + exp(-k d_i dt) (eta^_i(t_k) - mbar_i)).

Holding the messages constant instead makes every estimate lag the moving leader by about half a step,
and the ring's slow mode (the smallest eigenvalue of L_1 is 0.198) magnifies that lag: the paper
scenario's observer error then settles at 0.025-0.046 m instead of converging. The correction
eps_i = -k sum_j a_ij (eta^_i - m_ij) (what the estimate does beyond A^eta eta^_i) feeds the CLF row
(errata 11).

``true_leader`` gives every agent the exact leader state (no communication).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hmas_mj.config.scenario import Scenario
from hmas_mj.control.dynamics import leader_matrices, transition
from hmas_mj.control.tracker_kernels import fma
from hmas_mj.cyber.comms import Messages


@njit(cache=True, nogil=True, error_model="numpy")  # (x / 0 is inf or NaN, as in numpy)
def observer_step(
    index: np.ndarray, held: np.ndarray, degree: np.ndarray, eta_hat: np.ndarray, k: float, decay: np.ndarray,
    E: np.ndarray, eps: np.ndarray, new: np.ndarray,
) -> None:  # fmt: skip
    """:meth:`DistributedObserver.update` for two or more agents in one pass, bit for bit its numpy form:
    the sums of :func:`scatter_add`, eps = -k (d eta^ - total), mean = total / d, and
    new = (mean + decay (eta^ - mean)) @ E.T summed as OpenBLAS's gemm sums it for two or more rows (one
    chain of fused multiply-adds, :mod:`hmas_mj.control.tracker_kernels`)."""
    n, m = eta_hat.shape
    total = np.zeros((n, m))
    scatter_add(index, held, total)
    x = np.empty(m)
    for i in range(n):
        d = degree[i]
        for c in range(m):
            eps[i, c] = -k * (d * eta_hat[i, c] - total[i, c])
            mean = total[i, c] / d
            x[c] = mean + decay[i, 0] * (eta_hat[i, c] - mean)
        for j in range(E.shape[0]):
            acc = 0.0
            for c in range(m):
                acc = fma(x[c], E[j, c], acc)
            new[i, j] = acc


@njit(cache=True, nogil=True)
def scatter_add(index: np.ndarray, values: np.ndarray, out: np.ndarray) -> None:
    """out[index[e]] += values[e] for every row e in order: ``np.add.at``'s sums, the same additions in the
    same order (so bit for bit), without its per-call overhead."""
    for e in range(index.shape[0]):
        for c in range(values.shape[1]):
            out[index[e], c] += values[e, c]


class TrueLeaderObserver:
    """eta^_i = eta for every agent i (no communication involved)."""

    def __init__(self, n_agents: int):
        self.n_agents = n_agents

    communicates = False  # needs no messages: the run loop skips the channel

    def update(self, eta: np.ndarray, messages: Messages | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) estimates given the true leader state eta (4,), and eps = 0 (they obey A^eta exactly)."""
        est = np.broadcast_to(eta, (self.n_agents, eta.shape[0])).copy()
        return est, np.zeros_like(est)


class DistributedObserver:
    """The observer (10), vectorised over agents, advanced exactly over each control step."""

    def __init__(
        self,
        omega: float,
        gain: float,
        sender: np.ndarray,
        receiver: np.ndarray,
        n_agents: int,
        dt: float,
        initial: np.ndarray,
    ):
        """
        Args:
            omega: leader frequency [rad/s] (A^eta of (52)).
            gain: k.
            sender, receiver: (E,) each edge's sender (0 the leader, 1..N agents) and receiver (1..N).
            initial: (N, 4) initial estimates.
        """
        self.edge_sender = np.asarray(sender)
        A, _ = leader_matrices(omega)
        self.A = A
        self.k = gain
        self.n = n_agents
        self.edge_receiver = np.asarray(receiver) - 1  # 0-based agent index
        self.degree = np.bincount(self.edge_receiver, minlength=n_agents).astype(float)
        self.eta_hat = np.array(initial, float)
        self.E = transition(A, dt)
        self.decay = np.exp(-gain * self.degree * dt)[:, None]

    def laplacian(self) -> np.ndarray:
        """L_1 of (36): in-degrees (leader pins included) on the diagonal, minus follower edges."""
        L = np.diag(self.degree)
        follower = self.edge_sender > 0
        np.add.at(L, (self.edge_receiver[follower], self.edge_sender[follower] - 1), -1.0)
        return L

    def error_matrix(self) -> np.ndarray:
        """H = I (x) A^eta - k (L_1 (x) I) of (40): the error dynamics without masks or loss."""
        return np.kron(np.eye(self.n), self.A) - self.k * np.kron(self.laplacian(), np.eye(4))

    def correction(self, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4) sum_j a_ij m_ij and eps_i = -k sum_j a_ij (eta^_i - m_ij) at the current estimates."""
        total = np.zeros((self.n, 4))
        scatter_add(self.edge_receiver, held, total)
        eps = -self.k * (self.degree[:, None] * self.eta_hat - total)
        return total, eps

    communicates = True

    def update(self, eta: np.ndarray, messages: Messages) -> tuple[np.ndarray, np.ndarray]:
        """This step's estimates (N, 4) and eps (N, 4); then advance the estimates one step.

        Args:
            eta: the true leader state (unused: the agents know only what the messages say).
            messages: this step's, ``messages.decoded`` (E, 4) the message each edge's receiver holds.
        """
        current = self.eta_hat
        if self.n > 1:  # (one agent: numpy's vector-matrix product sums another way)
            eps, self.eta_hat = np.empty(current.shape), np.empty(current.shape)
            gains = (self.degree, current, float(self.k), self.decay, self.E)
            observer_step(self.edge_receiver, messages.decoded, *gains, eps, self.eta_hat)
            return current, eps
        current = current.copy()
        total, eps = self.correction(messages.decoded)
        mean = total / self.degree[:, None]
        self.eta_hat = (mean + self.decay * (current - mean)) @ self.E.T
        return current, eps


def make_observer(
    scenario: Scenario, sender: np.ndarray, receiver: np.ndarray, eta0: np.ndarray, rng: np.random.Generator
) -> DistributedObserver | TrueLeaderObserver:
    """The observer named by ``observer.kind``; the distributed one starts at the leader's initial state
    eta0 plus a seeded error of ``observer.initial_error_std`` (position [m], velocity [m/s])."""
    n = len(scenario.agents)
    if scenario.observer.kind != "distributed":
        return TrueLeaderObserver(n)
    std_p, std_v = scenario.observer.initial_error_std
    std = np.array([std_p, std_p, std_v, std_v])
    initial = eta0 + rng.normal(size=(n, 4)) * std
    return DistributedObserver(
        scenario.leader.omega, scenario.observer.gain, sender, receiver, n, scenario.run.control_dt, initial
    )
