"""The cyber layer's channel: masks (6), their schedules, decoding, packet loss, and an eavesdropper.

Every control step each sender j (the leader, index 0, and every agent j = 1..N) transmits
eta_bar_j = x_j + delta_j(t) (9), x_0 = eta, x_j = eta^_j. Along each graph edge the message is lost
with a Bernoulli probability (``comms.loss_leader`` on leader -> follower links, ``comms.loss_follower``
on the others); a receiver keeps the last message it decoded on that edge. With ``comms.hold = "model"``
(the default) the held message evolves with the leader model A^eta, as the observer assumes between
arrivals; ``"zero_order"`` keeps it constant. A message that arrives is decoded by the receiver as
eta_bar_j - delta'_i(t) (errata 20): during its own periodic window the receiver subtracts the
periodic mask it generates itself, delta'_i = c_i mu b(t + tau_i); otherwise nothing.

Masks (``privacy.scheme``):

* ``none``: delta = 0.
* ``ipp`` (the paper's intermittent privacy-preserving mechanism): delta_j(t) = c_j mu (b_P(t + tau_j) +
  b_T,j(t)). b_P is the bump (6) over the periodic windows (mP, mP + W) shared by the legitimate agents;
  b_T,j is agent j's local threat-triggered window of length ``threat_window``, opened when its smallest
  barrier value h falls below h0 = ``threat_threshold`` outside a periodic window. Receivers subtract
  nothing for threat windows (they cannot know them).
* ``periodic``: ``ipp`` without the threat trigger.
* ``vanishing``: delta_j(t) = c_j mu exp(-decay t): a decaying offset that nobody subtracts, in the style
  of Altafini's dynamical privacy masks (C. Altafini, "A dynamical approach to privacy preserving average
  consensus", CDC 2019), which protect the initial state and vanish so consensus is exact.
* ``permanent``: delta_j = c_j mu, a constant offset nobody subtracts (the irreversible leakage the paper
  criticises: receivers converge to a biased value).
* ``modal`` (ours, docs/privacy.md): delta_j(t) = c_j S(t), S a keyed pad in the span of the leader's modes:
  on each ``segment`` of local time S(t) = exp(A^eta (t - t_m)) z_m, with z_m drawn from ``key`` (position
  and velocity parts of the norms of mu's pairs, in keyed directions), changing smoothly to the next pad over the last
  ``blend`` seconds of the segment. Always on (no gaps), and between blends a trajectory of the leader's own
  model: a fit to the leader's modes, or a test of the model, cannot tell it from the private value.
  Receivers know the pads (the group key) and subtract their own c_i S(t + tau_i); the residual is
  (c_j - c_i) S.
* ``noise``: delta_j ~ N(0, diag(noise_std^2)) drawn afresh for every message, in the style of Mo and
  Murray's privacy-preserving average consensus (Y. Mo and R. M. Murray, "Privacy preserving average
  consensus", IEEE TAC 2017). Their noise is correlated over time and sums to zero; ours is white, the
  simpler and more common variant.

Presets (``privacy.preset``): ``paper`` uses the calibrated constants of errata 20 (Table I's scales
:data:`PAPER_SCALES`, windows starting at mP, the configured sharpness, masks along mu): a calibration
chosen to reproduce the paper's numbers. ``keyed`` draws them from ``privacy.key``: per sender a scale
c_j ~ U[1 - scale_spread, 1 + scale_spread] (each agent's own), and for the team (the group key the
legitimate agents share) the windows' phase ~ U[0, period), the sharpness ~ U[0.01, 0.05] and a rotation of
mu's position and velocity pairs ~ U[0, 2 pi). Explicit ``privacy.scales`` override the scales of either.

The bump (6) with the sharpness of errata 19: b(t) = exp(r / ((T0 - t)(T1 - t))) on (T0, T1), zero
elsewhere, with r = ``sharpness`` * L^2 for a window of length L, so its peak is exp(-4 sharpness) (92%
of mu for the default 0.02). mu = (a_p, a_p, a_v, a_v) from ``privacy.amplitude`` = (a_p, a_v).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from hmas_mj.config.scenario import LEADER, Scenario
from hmas_mj.errors import DesignError

# Table I's per-sender scales (errata 20): leader first, then agents 1..6.
PAPER_SCALES = (1.0, 0.85, 1.15, 0.86, 1.2, 0.8, 1.1)


def bump(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float) -> np.ndarray:
    """The smooth bump (6) of peak exp(-4 sharpness): exp(r / ((t0 - t)(t1 - t))), r = sharpness L^2.

    Every argument broadcasts; zero outside (t0, t1) (and wherever t1 <= t0).
    """
    t, t0, t1 = np.broadcast_arrays(np.asarray(t, float), np.asarray(t0, float), np.asarray(t1, float))
    out = np.zeros(t.shape)
    inside = (t > t0) & (t < t1)
    if inside.any():
        L = t1[inside] - t0[inside]
        out[inside] = np.exp(sharpness * L * L / ((t0[inside] - t[inside]) * (t1[inside] - t[inside])))
    return out


def zero_mean_bump(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float) -> np.ndarray:
    """The bump (6) reshaped so that its integral and its first moment over the window vanish.

    b(t) (1 - c x^2), x = (t - t_mid) / L, with c = int b / int b x^2 over the window, scaled so that its
    largest magnitude equals the bump's peak exp(-4 sharpness) (|delta| <= |mu| still holds). It is as smooth
    as (6) and vanishes with every derivative at both ends. A pulse w(t) drives the observer's slow modes
    mostly through int w and int (t - t_mid) w; with both zero, a window that nobody decodes leaves the
    estimates almost where it found them (the remedy for the bias of threat windows, docs/cyber_layer.md).
    """
    c, scale = _zero_mean_constants(sharpness)
    t, t0, t1 = np.broadcast_arrays(np.asarray(t, float), np.asarray(t0, float), np.asarray(t1, float))
    b = bump(t, t0, t1, sharpness)
    with np.errstate(invalid="ignore"):  # windows not open yet have t0 = -inf
        x = np.where(b > 0, (t - 0.5 * (t0 + t1)) / np.where(b > 0, t1 - t0, 1.0), 0.0)
    return b * (1.0 - c * x * x) * scale


@functools.cache
def _zero_mean_constants(sharpness: float) -> tuple[float, float]:
    """(c, scale) of :func:`zero_mean_bump` for one sharpness, by quadrature on the unit window."""
    x = np.linspace(-0.5, 0.5, 20001)[1:-1]
    b = np.exp(sharpness / (x * x - 0.25))  # the bump (6) on a window of length 1, centred
    c = float(np.trapezoid(b, x) / np.trapezoid(b * x * x, x))
    return c, float(np.exp(-4 * sharpness) / np.abs(b * (1 - c * x * x)).max())


# A bump whose peak is below this fraction of its amplitude masks nothing (and its quadrature underflows).
_MIN_PEAK = 1e-12


def _smooth_step(x: np.ndarray) -> np.ndarray:
    """A C-infinity step from 0 at x <= 0 to 1 at x >= 1 (f(x) / (f(x) + f(1 - x)), f(x) = exp(-1/x))."""
    x = np.clip(np.asarray(x, float), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        f = np.where(x > 0, np.exp(-1.0 / np.where(x > 0, x, 1.0)), 0.0)
        g = np.where(x < 1, np.exp(-1.0 / np.where(x < 1, 1.0 - x, 1.0)), 0.0)
    return f / (f + g)


def periodic_bump(t_local: np.ndarray, period: float, window: float, sharpness: float) -> np.ndarray:
    """b_P: the bump over the periodic windows (mP, mP + window), m = 0, 1, ..., at local times t."""
    t_local = np.asarray(t_local, float)
    start = np.floor(t_local / period) * period
    return bump(t_local, start, start + window, sharpness)


def in_periodic_window(t_local: np.ndarray, period: float, window: float) -> np.ndarray:
    phase = np.asarray(t_local, float) % period
    return (phase > 0) & (phase < window)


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


class Channel:
    """Masks, decoding, Bernoulli loss and zero-order hold for the edges of the communication graph."""

    def __init__(
        self,
        scenario: Scenario,
        rng_loss: np.random.Generator,
        rng_noise: np.random.Generator,
        clock_offsets: np.ndarray,
        leader_step: np.ndarray,
    ):
        """
        Args:
            rng_loss, rng_noise: seeded generators for the packet losses and the ``noise`` scheme.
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
        self.scheme = p.scheme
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
        if self.scheme in ("ipp", "periodic"):  # the schemes built from the bump (6)
            self._check_masks(scenario.source)
        # The modal scheme's pads z_m, one per segment of local time (a few spare for the clocks).
        self.omega = scenario.leader.omega
        n_seg = int(np.ceil((scenario.run.duration + 2 * comms.clock_offset) / p.segment)) + 3
        # Each pad has the norm of mu per pair (position, velocity) and a keyed direction per pair: every key
        # masks as much, and none reveals more through its size.
        ang = key_rng.uniform(0.0, 2 * np.pi, size=(n_seg, 2)) if p.scheme == "modal" else np.zeros((0, 2))
        r_p, r_v = np.hypot(self.mu[0], self.mu[1]), np.hypot(self.mu[2], self.mu[3])
        self.pads = np.stack(
            [r_p * np.cos(ang[:, 0]), r_p * np.sin(ang[:, 0]), r_v * np.cos(ang[:, 1]), r_v * np.sin(ang[:, 1])],
            axis=1,
        )
        self.tau = np.asarray(clock_offsets, float)  # (N + 1,) local clock offsets [s]
        # Threat-window mask vectors per agent (N, 4): mu itself ("aligned"), or mu's position and
        # velocity pairs turned by 2 pi (j - 1) / N ("spread"), so that windows open at the same time
        # (an obstacle inside the formation is near everyone) cancel instead of adding up.
        if p.threat_directions == "spread" and self.n > 1:
            ang = 2 * np.pi * np.arange(self.n) / self.n
            c, s_ = np.cos(ang), np.sin(ang)
            mp, mv = self.mu[0], self.mu[2]
            self.threat_mu = np.stack([mp * (c - s_), mp * (s_ + c), mv * (c - s_), mv * (s_ + c)], axis=1)
        else:
            self.threat_mu = np.broadcast_to(self.mu, (self.n, 4)).copy()
        self.threat_start = np.full(self.n, -np.inf)
        self.held: np.ndarray | None = None
        self.rng_loss = rng_loss
        self.rng_noise = rng_noise
        self.hold_step = leader_step if comms.hold == "model" else np.eye(4)

    # ---- masks --------------------------------------------------------------------------------------


    def _check_masks(self, source: str) -> None:
        """Refuse a sharpness whose bump (6) has no finite, non-zero peak (the mask would be 0 or NaN)."""
        peak = float(np.exp(-4 * self.sharpness))  # the bump's largest value, on a window of any length
        with np.errstate(all="ignore"):
            c, scale = _zero_mean_constants(self.sharpness)
        if not (peak > _MIN_PEAK and np.isfinite(c) and np.isfinite(scale)):
            raise DesignError(
                f"{source}: privacy.sharpness = {self.sharpness:g} gives masks whose peak "
                f"exp(-4 sharpness) = {peak:.3g} is below {_MIN_PEAK:g} of privacy.amplitude: the masks "
                f"would vanish; the paper uses 0.02, and sharpness <= {-np.log(_MIN_PEAK) / 4:.3g} keeps a mask"
            )

    def _periodic(self, t: float) -> np.ndarray:
        """(N + 1,) b_P at every sender's local clock."""
        return periodic_bump(t + self.tau - self.phase, self.p.period, self.p.window, self.sharpness)

    def _leader_flow(self, z: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(n, 4) exp(A^eta s_i) z_i for the leader's harmonic model, in closed form."""
        w = self.omega
        c, sn = np.cos(w * s)[:, None], np.sin(w * s)[:, None]
        pos, vel = z[:, :2], z[:, 2:]
        return np.hstack([c * pos + sn / w * vel, -w * sn * pos + c * vel])

    def modal_pad(self, t_local: np.ndarray) -> np.ndarray:
        """(n, 4) the modal scheme's S at the local times t_local (see the module docstring)."""
        seg, blend = self.p.segment, self.p.blend
        tl = np.asarray(t_local, float) + seg  # shifted so a negative clock offset stays in pad 0
        m = np.floor(tl / seg).astype(int)
        into = tl - m * seg
        out = self._leader_flow(self.pads[m], into)
        x = (into - (seg - blend)) / blend  # 0..1 over the blend
        mix = x > 0
        if mix.any():
            nxt = self._leader_flow(self.pads[m[mix] + 1], into[mix] - seg)
            w = _smooth_step(x[mix])[:, None]
            out[mix] = (1 - w) * out[mix] + w * nxt
        return out

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N + 1, 4) delta_j(t) and (N,) open threat windows, given each agent's smallest barrier h."""
        s, p = self.scheme, self.p
        n1 = self.n + 1
        threat = np.zeros(self.n, dtype=bool)
        if s == "none":
            return np.zeros((n1, 4)), threat
        if s == "permanent":
            return self.scales[:, None] * self.mu, threat
        if s == "vanishing":
            return self.scales[:, None] * self.mu * np.exp(-p.decay * t), threat
        if s == "noise":
            std = np.array([p.noise_std[0], p.noise_std[0], p.noise_std[1], p.noise_std[1]])
            return self.rng_noise.normal(size=(n1, 4)) * std, threat
        if s == "modal":
            return self.scales[:, None] * self.modal_pad(t + self.tau), threat
        b = self._periodic(t)
        delta = self.scales[:, None] * self.mu * b[:, None]
        if s == "ipp":
            local = t + self.tau[1:] - self.phase
            quiet = ~in_periodic_window(local, p.period, p.window)
            closed = t >= self.threat_start + p.threat_window
            trigger = quiet & closed & (min_h < p.threat_threshold)
            self.threat_start[trigger] = t
            threat = t < self.threat_start + p.threat_window
            shape = zero_mean_bump if p.threat_shape == "zero_mean" else bump
            bt = shape(t, self.threat_start, self.threat_start + p.threat_window, self.sharpness)
            delta[1:] += self.scales[1:, None] * self.threat_mu * bt[:, None]
        return delta, threat

    def decode_offsets(self, t: float) -> np.ndarray:
        """(N + 1, 4) delta'_i(t): what each receiver subtracts (its own periodic or modal mask, or nothing)."""
        if self.scheme == "modal":
            return self.scales[:, None] * self.modal_pad(t + self.tau)
        if self.scheme not in ("ipp", "periodic"):
            return np.zeros((self.n + 1, 4))
        return self.scales[:, None] * self.mu * self._periodic(t)[:, None]

    # ---- the step -------------------------------------------------------------------------------------

    def step(self, t: float, eta: np.ndarray, estimates: np.ndarray, min_h: np.ndarray) -> Messages:
        """Send, lose, decode and hold this step's messages.

        Args:
            eta: (4,) the leader's true state; estimates: (N, 4) the agents' eta^_j.
            min_h: (N,) each agent's smallest barrier value (for the threat trigger).
        """
        delta, threat = self.masks(t, min_h)
        sent = np.vstack([eta, estimates]) + delta
        decoded_now = sent[self.sender] - self.decode_offsets(t)[self.receiver]
        lost = self.rng_loss.random(self.sender.size) < self.loss
        if self.held is None:  # the first message of every link arrives (receivers start informed)
            self.held = decoded_now.copy()
            lost[:] = False
        else:
            self.held = np.where(lost[:, None], self.held @ self.hold_step.T, decoded_now)
        return Messages(sent, delta, self.held.copy(), lost, threat)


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
