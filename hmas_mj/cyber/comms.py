"""The cyber layer's channel: the masks (6) a scheme adds, decoding, packet loss, hold, and an eavesdropper.

Every control step each sender j (the leader, index 0, and every agent j = 1..N) transmits
eta_bar_j = x_j + delta_j(t) (9), x_0 = eta, x_j = eta^_j. Along each graph edge the message is lost
with a Bernoulli probability (``comms.loss_leader`` on leader -> follower links, ``comms.loss_follower``
on the others); a receiver keeps the last message it decoded on that edge. With ``comms.hold = "model"``
(the default) the held message evolves with the leader model A^eta, as the observer assumes between
arrivals; ``"zero_order"`` keeps it constant. A message that arrives is decoded by the receiver as
eta_bar_j - delta'_i(t) (errata 20): during its own periodic window the receiver subtracts the
periodic mask it generates itself, delta'_i = c_i mu b(t + tau_i); otherwise nothing.

Masks (``privacy.scheme``): one module per scheme in :mod:`hmas_mj.cyber.masks` (``none``, ``ipp``,
``periodic``, ``vanishing``, ``permanent``, ``noise``, ``modal``), or a plug-in meeting
:class:`hmas_mj.cyber.masks.MaskScheme`, named by its import path.

Presets (``privacy.preset``): ``paper`` uses the calibrated constants of errata 20 (Table I's scales
:data:`PAPER_SCALES`, windows starting at mP, the configured sharpness, masks along mu): a calibration
chosen to reproduce the paper's numbers. ``keyed`` draws them from ``privacy.key``: per sender a scale
c_j ~ U[1 - scale_spread, 1 + scale_spread] (each agent's own), and for the team (the group key the
legitimate agents share) the windows' phase ~ U[0, period), the sharpness ~ U[0.01, 0.05] and a rotation of
mu's position and velocity pairs ~ U[0, 2 pi). Explicit ``privacy.scales`` override the scales of either.

mu = (a_p, a_p, a_v, a_v) from ``privacy.amplitude`` = (a_p, a_v); the bump (6) and its sharpness are in
:mod:`hmas_mj.cyber.masks.bumps`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hmas_mj.config.scenario import LEADER, Scenario
from hmas_mj.control.tracker_kernels import fma
from hmas_mj.cyber.link_security import Wire
from hmas_mj.cyber.masks import MaskContext, MaskScheme, make_scheme

# Table I's per-sender scales (errata 20): leader first, then agents 1..6.
PAPER_SCALES = (1.0, 0.85, 1.15, 0.86, 1.2, 0.8, 1.1)


@dataclass
class Messages:
    """One control step of the channel.

    Attributes:
        sent: (N + 1, 4) eta_bar_j as transmitted (row 0 the leader).
        masks: (N + 1, 4) delta_j.
        decoded: (E, 4) what each edge's receiver holds after this step (decoded, or the last held).
        lost: (E,) whether this step's message on each edge was lost.
        threat_open: (N,) agents whose threat-triggered window is open.
    """

    sent: np.ndarray
    masks: np.ndarray
    decoded: np.ndarray
    lost: np.ndarray
    threat_open: np.ndarray


@njit(cache=True, nogil=True)
def deliver(
    sent: np.ndarray, offsets: np.ndarray, sender: np.ndarray, receiver: np.ndarray, lost: np.ndarray,
    held: np.ndarray, hold_step: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """One step of every link, bit for bit :meth:`Channel.step`'s numpy form for two or more links:
    ``out = where(~lost, sent[sender] - offsets[receiver], held @ hold_step.T)``, the held rows' product
    summed as OpenBLAS's gemm sums it (one chain of fused multiply-adds, as
    :mod:`hmas_mj.control.tracker_kernels` explains)."""
    m = sent.shape[1]
    for e in range(sender.shape[0]):
        if not lost[e]:
            for c in range(m):
                out[e, c] = sent[sender[e], c] - offsets[receiver[e], c]
        else:
            for j in range(m):
                acc = 0.0
                for c in range(m):
                    acc = fma(held[e, c], hold_step[j, c], acc)
                out[e, j] = acc


class Channel:
    """Masks, decoding, Bernoulli loss and zero-order hold for the edges of the communication graph."""

    def __init__(
        self,
        scenario: Scenario,
        rng_loss: np.random.Generator,
        rng_noise: np.random.Generator,
        clock_offsets: np.ndarray,
        leader_step: np.ndarray,
        rng_attack: np.random.Generator | None = None,
    ):
        """
        Args:
            rng_loss, rng_noise: seeded generators for the packet losses and the ``noise`` scheme.
            rng_attack: the attacks' (the jams' losses); None: a stream of the scenario's seed.
            clock_offsets: (N + 1,) each sender's local clock offset tau [s] (the leader's first).
            leader_step: exp(A^eta dt), which the ``model`` hold applies to a held message each step.
        """
        names = [LEADER, *scenario.agent_names]
        index = {n: i for i, n in enumerate(names)}
        self.n = len(scenario.agents)
        self.sender = np.array([index[a] for a, _ in scenario.graph.edges])
        self.receiver = np.array([index[b] for _, b in scenario.graph.edges])  # 1..N
        comms = scenario.comms
        self.loss = np.where(self.sender == 0, comms.loss_leader, comms.loss_follower)
        p = scenario.privacy
        self.p = p
        self.mu = np.array([p.amplitude[0], p.amplitude[0], p.amplitude[1], p.amplitude[1]])
        # The key's own stream: the same key gives the same masks whatever the run's seed.
        key_rng = np.random.default_rng(np.random.SeedSequence([p.key, 0x6D61736B]))
        self.phase, self.sharpness = 0.0, p.sharpness  # the windows start at mP + phase
        if p.scales is not None:
            self.scales = np.array(p.scales, float)
        elif p.preset == "keyed":
            self.scales = 1.0 + p.scale_spread * key_rng.uniform(-1.0, 1.0, self.n + 1)
        elif len(PAPER_SCALES) == self.n + 1:
            self.scales = np.array(PAPER_SCALES)
        else:  # other team sizes: distinct scales in [0.8, 1.2], the leader at 1
            self.scales = np.concatenate([[1.0], np.linspace(0.8, 1.2, self.n)])
        if p.preset == "keyed":
            self.phase = float(key_rng.uniform(0.0, p.period))
            self.sharpness = float(key_rng.uniform(0.01, 0.05))
            turn = key_rng.uniform(0.0, 2 * np.pi)
            c_, s_ = np.cos(turn), np.sin(turn)
            mp, mv = self.mu[0], self.mu[2]  # (1, 1) turned by `turn`: the same norm per pair
            self.mu = np.array([mp * (c_ - s_), mp * (s_ + c_), mv * (c_ - s_), mv * (s_ + c_)])
        self.tau = np.asarray(clock_offsets, float)  # (N + 1,) local clock offsets [s]
        gain = scenario.observer.gain if scenario.observer.kind == "distributed" else 0.0
        in_degree = np.bincount(self.receiver - 1, minlength=self.n)
        ctx = MaskContext(
            p, self.n, self.mu, self.scales, self.phase, self.sharpness, self.tau, scenario.leader.omega,
            scenario.run.duration + 2 * comms.clock_offset, key_rng, rng_noise, scenario.source,
            scenario.run.control_dt, gain, in_degree,
        )  # fmt: skip
        self.masker: MaskScheme = make_scheme(p.scheme, ctx)
        self.held: np.ndarray | None = None
        self.rng_loss = rng_loss
        self.hold_step = leader_step if comms.hold == "model" else np.eye(4)
        # Packet by packet only where messages are sealed or attacked: else one array operation per step.
        self.wire: Wire | None = None
        if comms.auth != "none" or scenario.attacks:
            rng = rng_attack if rng_attack is not None else np.random.default_rng(scenario.run.seed)
            self.wire = Wire(scenario, self.sender, self.receiver, rng)
        self._k = 0

    # ---- masks ----------------------------------------------------------------------------------------

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N + 1, 4) delta_j(t) and (N,) open threat windows, given each agent's smallest barrier h."""
        return self.masker.masks(t, min_h)

    def decode_offsets(self, t: float) -> np.ndarray:
        """(N + 1, 4) delta'_i(t): what each receiver subtracts (its own periodic or modal mask, or 0)."""
        return self.masker.decode_offsets(t)

    # ---- the step -------------------------------------------------------------------------------------

    def step(self, t: float, eta: np.ndarray, estimates: np.ndarray, min_h: np.ndarray) -> Messages:
        """Send, lose, decode and hold this step's messages.

        Args:
            eta: (4,) the leader's true state; estimates: (N, 4) the agents' eta^_j.
            min_h: (N,) each agent's smallest barrier value (for the threat trigger).
        """
        delta, threat = self.masks(t, min_h)
        sent = np.empty(delta.shape)  # (np.vstack([eta, estimates]) + delta, without the stacking's copy)
        sent[0], sent[1:] = eta, estimates
        sent += delta
        lost = self.rng_loss.random(self.sender.size) < self.loss
        first = self.held is None  # the first message of every link arrives (receivers start informed)
        if self.wire is None and not first and lost.size > 1:
            # the usual step, compiled (with two or more links numpy's product below sums as it does)
            held, offsets = np.empty(self.held.shape), self.decode_offsets(t)
            deliver(sent, offsets, self.sender, self.receiver, lost, self.held, self.hold_step, held)
            self._k += 1
            self.held = held
            return Messages(sent, delta, held.copy(), lost, threat)
        if self.wire is None:
            decoded_now, arrived = sent[self.sender] - self.decode_offsets(t)[self.receiver], ~lost
        else:
            decoded_now, arrived = self.wire.deliver(self._k, sent, lost, informed=first)
            decoded_now -= self.decode_offsets(t)[self.receiver]
        self._k += 1
        if first:
            self.held = decoded_now.copy()
            lost[:] = False
        else:
            self.held = np.where(arrived[:, None], decoded_now, self.held @ self.hold_step.T)
        return Messages(sent, delta, self.held.copy(), lost, threat)

    def security_summary(self) -> dict[str, object] | None:
        """The wire's counters (authentication, attacks) for metrics.json; None on a plain channel."""
        return None if self.wire is None else self.wire.summary()


class Eavesdropper:
    """A passive attacker on one sender's outgoing link: it reads every message and knows no mask.

    It is built from the tapped sender's index alone and never sees the channel, the schedule, the
    scales or the clocks: its estimate of the sender's private value is the message itself.
    """

    def __init__(self, sender: int):
        self.sender = sender

    def estimate(self, sent: np.ndarray) -> np.ndarray:
        """(4,) the attacker's estimate from the (N + 1, 4) transmitted messages."""
        return sent[self.sender].copy()


def tap(scenario: Scenario, channel: Channel) -> tuple[Eavesdropper | None, int | None]:
    """The eavesdropper on ``privacy.eavesdrop``'s outgoing link (None without one), and the channel edge
    of the legitimate neighbour it is compared with: the tapped agent's first receiver (None if it has no
    outgoing edge)."""
    if scenario.privacy.eavesdrop is None:
        return None, None
    j = list(scenario.agent_names).index(scenario.privacy.eavesdrop) + 1
    out = np.nonzero(channel.sender == j)[0]
    return Eavesdropper(j), (int(out[np.argmin(channel.receiver[out])]) if out.size else None)


def draw_clocks(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(N + 1,) each node's clock offset [s] (the leader's is 0): uniform in +-``comms.clock_offset``."""
    n = len(scenario.agents)
    tau = scenario.comms.clock_offset
    return np.concatenate([[0.0], rng.uniform(-tau, tau, n)]) if tau > 0 else np.zeros(n + 1)
