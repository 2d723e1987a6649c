"""Eavesdroppers: attackers that read masked messages off the wire and estimate the private value.

Every attacker sees only what a passive listener on its tapped links can see, plus what is public
(:class:`PublicKnowledge`): the control step, the leader's dynamics A^eta, the graph, the name of the mask
scheme and, where the scheme makes them public, its mask family's shape parameters and its schedule. It is
never handed the channel, a scenario, a seed or a key: ``tests/test_eavesdroppers.py`` walks every object
an attacker holds.

The private value of sender j is what it masks, x_j = eta^_j (its leader estimate); the tapped stream is
m_k = x_j(t_k) + delta_j(t_k). Attackers run after the run on the recorded stream, causally: the estimate at
step k uses m_0..m_k only (tested by changing the future). Phi = exp(A^eta dt) is the public one-step map.

* ``naive``: m_k itself (the paper's eavesdropper).
* ``gap``: finds the samples between the periodic windows, where the paper's masks are zero (from the
  public schedule and the one-step residual |C (m_i - Phi m_i-1)| / dt, :class:`Gap`), and carries the last
  such sample forward with Phi.
* ``model_fit``: the least-squares fit of the last ``fit_window`` seconds to the span of the leader's modes,
  m_k-i ~ Phi^-i x, read at the window's end. A bump is not in that span, so the fit removes part of it.
* ``shape_fit``: knows the bump family (6): fits x and one amplitude vector a of a bump (or, for a public
  period, of a periodic bump train) over a grid of window starts, lengths and sharpness values, m_k-i ~
  Phi^-i x + a b(t_k-i), by least squares every ``update`` seconds, and carries x forward with Phi between
  (the grids' resolution, 0.2 s and three sharpness values, bounds how well it fits a keyed mask).
* ``colluding``: taps the target's link and the links of k - 1 senders that the target listens to; wherever
  one of them is clean (as ``gap`` tests it) it takes their mean (the agents' estimates all follow the one
  leader), and otherwise carries the last clean mean forward.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.linalg

from hmas_mj.config.plugins import build_plugin, is_import_path, load_plugin
from hmas_mj.config.scenario import ATTACKERS, LEADER, Scenario
from hmas_mj.control.dynamics import leader_matrices
from hmas_mj.cyber.masks.bumps import bump_grid, bump_train_grid, zero_mean_constants
from hmas_mj.errors import ScenarioError


@dataclass(frozen=True)
class PublicKnowledge:
    """What every eavesdropper may know. None marks what the scheme keeps secret.

    Attributes:
        dt: the control step [s] (one message per step).
        leader_dynamics: (4, 4) the leader's dynamics A^eta.
        scheme: the mask scheme's name.
        shape: the mask family, "bump" or "zero_mean_bump" (the ipp and periodic schemes), or None.
        sharpness: the bump's sharpness, or None where keyed.
        window: the periodic window length [s], or None.
        period: the schedule's period [s], or None.
        phase: where the schedule's windows start within the period [s] (0 for the paper's windows
            (mP, mP + W)), or None where keyed.
        clock_offset: the largest clock offset between senders [s] (the schedule's tolerance).
        threat_window: the threat-triggered window length [s], or None.
        edges: the communication graph (sender, receiver), 0 the leader.
        observer_gain: the observer's gain k of (10), the design's published constant (None where the
            agents do not run the distributed observer).
        segment, blend: ``modal``'s pad and blend lengths [s] (None for other schemes).
    """

    dt: float
    leader_dynamics: np.ndarray
    scheme: str
    shape: str | None = None
    sharpness: float | None = None
    window: float | None = None
    period: float | None = None
    phase: float | None = None
    clock_offset: float = 0.0
    threat_window: float | None = None
    edges: tuple[tuple[int, int], ...] = ()
    observer_gain: float | None = None
    segment: float | None = None
    blend: float | None = None

    @property
    def step(self) -> np.ndarray:
        """Phi = exp(A^eta dt)."""
        return scipy.linalg.expm(self.leader_dynamics * self.dt)


def _back_maps(public: PublicKnowledge, n: int, stride: int) -> np.ndarray:
    """(n, 4, 4) Phi^-(i stride), i = 0..n-1: a state at the window's end mapped back i samples."""
    back = np.linalg.inv(public.step)
    if stride > 1:
        back = np.linalg.matrix_power(back, stride)
    out = np.empty((n, 4, 4))
    out[0] = np.eye(4)
    for i in range(1, n):
        out[i] = back @ out[i - 1]
    return out


def residual_rate(public: PublicKnowledge, m: np.ndarray) -> np.ndarray:
    """(T,) |C (m_k - Phi m_k-1)| / dt [m/s]: how far the position part leaves the leader model per step
    (0 at k = 0)."""
    r = np.zeros(m.shape[0])
    if m.shape[0] > 1:
        d = m[1:] - m[:-1] @ public.step.T
        r[1:] = np.hypot(d[:, 0], d[:, 1]) / public.dt
    return r


def _causal_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of the last n samples (fewer at the start), along axis 0."""
    c = np.cumsum(x, axis=0)
    out = c.copy()
    out[n:] = c[n:] - c[:-n]
    counts = np.minimum(np.arange(1, x.shape[0] + 1), n)
    return out / counts.reshape((-1,) + (1,) * (x.ndim - 1))


def _carry(public: PublicKnowledge, m: np.ndarray, clean: np.ndarray) -> np.ndarray:
    """m_k where clean, else Phi^(k - c) m_c from the last clean step c (m_k before any clean step)."""
    est = m.copy()
    phi = public.step
    last = None
    for k in range(m.shape[0]):
        if clean[k]:
            last = est[k] = m[k]
        elif last is not None:
            last = phi @ last
            est[k] = last
    return est


@dataclass
class Naive:
    """The raw message."""

    public: PublicKnowledge
    name: str = "naive"

    def estimate(self, m: np.ndarray) -> np.ndarray:
        """(T, 4) estimates of the private value from the (T, 4) tapped stream."""
        return np.array(m, dtype=float)


@dataclass
class Gap:
    """Carries the last sample that it takes as unmasked forward with Phi (see the module docstring).

    With a public schedule (period P, window W and phase) the gaps are where the schedule says, shrunk by
    the clock tolerance at both ends. With a public P and W but a secret phase, the attacker folds the
    stream's distance from its own :class:`ModelFit` over P (everything heard so far) and takes as the gap
    the P - W long stretch of phases where that distance is smallest (updated every ``update`` seconds).
    Without a public schedule a sample is clean where the one-step residual's mean over ``smooth``
    seconds is under ``threshold`` [m/s] (a flat mask passes that test: it is the weakest of the three).
    """

    public: PublicKnowledge
    threshold: float = 0.02  # [m/s]
    smooth: float = 0.2  # [s]
    update: float = 1.0  # [s]
    name: str = "gap"

    def clean(self, m: np.ndarray) -> np.ndarray:
        """(T,) the samples this attacker takes as unmasked."""
        pub = self.public
        if pub.period and pub.window and pub.window < pub.period:
            if pub.phase is not None:
                t = np.arange(m.shape[0]) * pub.dt
                phase = (t - pub.phase - pub.window) % pub.period
                tol = pub.clock_offset
                return (phase > tol) & (phase < pub.period - pub.window - tol)
            return self._folded(m)
        n = max(1, int(round(self.smooth / pub.dt)))
        ok = _causal_mean(residual_rate(pub, m), n) < self.threshold
        ok[0] = False  # no residual before the second sample
        return ok

    def _folded(self, m: np.ndarray) -> np.ndarray:
        """Secret phase: the stream's deviation from a least-squares fit of everything heard so far to the
        leader's modes, along its principal direction, folded over P. A flat bump over W of every P seconds
        leaves the fold near one level most of the period; the gap is the P - W long stretch farthest from
        that level (the median)."""
        pub = self.public
        bins = max(1, int(round(pub.period / pub.dt)))
        gap = max(1, int(round((pub.period - pub.window) / pub.dt)))
        every = max(1, int(round(self.update / pub.dt)))
        T = m.shape[0]
        ok = np.zeros(T, dtype=bool)
        phi = pub.step
        # Psi_k = Phi^k maps x_0 to step k: the fit of m_0..m_a-1 is x_0 = (sum Psi^T Psi)^-1 sum Psi^T m.
        Psi = np.empty((T, 4, 4))
        Psi[0] = np.eye(4)
        for k in range(1, T):
            Psi[k] = phi @ Psi[k - 1]
        N = np.cumsum(np.einsum("kji,kjl->kil", Psi, Psi), axis=0)
        R = np.cumsum(np.einsum("kji,kj->ki", Psi, m), axis=0)
        for a in range(2 * bins, T, every):
            x0 = np.linalg.solve(N[a - 1], R[a - 1])
            dev = m[:a, :2] - np.einsum("kij,j->ki", Psi[:a, :2], x0)
            u = np.linalg.svd(dev - dev.mean(axis=0), full_matrices=False)[2][0]
            s = dev @ u
            total = np.bincount(np.arange(a) % bins, s, minlength=bins)
            count = np.bincount(np.arange(a) % bins, minlength=bins)
            prof = np.abs(total / np.maximum(count, 1) - np.median(s))
            run = np.convolve(np.concatenate([prof, prof[: gap - 1]]), np.ones(gap), "valid")[:bins]
            start = int(np.argmax(run))
            b = min(T, a + every)
            ok[a:b] = (np.arange(a, b) - start) % bins < gap
        return ok

    def estimate(self, m: np.ndarray) -> np.ndarray:
        m = np.asarray(m, float)
        return _carry(self.public, m, self.clean(m))


@dataclass
class ModelFit:
    """The least-squares fit of the last ``fit_window`` seconds to the leader's modes (module docstring)."""

    public: PublicKnowledge
    fit_window: float = 10.0  # [s]
    stride: int = 5  # use every stride-th sample of the window
    name: str = "model_fit"

    def _window(self) -> int:
        return max(2, int(round(self.fit_window / (self.public.dt * self.stride))))

    def operator(self, P: np.ndarray | None = None) -> np.ndarray:
        """(n, 4, 4) G_i with x^ = sum_i G_i m_k-i stride for a full window (the closed form of the fit);
        ``P`` the window's back maps, when the caller has them."""
        if P is None:
            P = _back_maps(self.public, self._window(), self.stride)
        N = np.einsum("nji,njk->ik", P, P)
        return np.einsum("ij,nkj->nik", np.linalg.inv(N), P)

    def estimate(self, m: np.ndarray) -> np.ndarray:
        m = np.asarray(m, float)
        T = m.shape[0]
        n = self._window()
        P = _back_maps(self.public, n, self.stride)
        out = np.empty_like(m)
        # Steps with a full window: one matrix product per chunk of steps, x^_t = sum_(n,k) G_nik m_(t-n)k
        # (through BLAS: einsum's loop over the 4n terms took most of the metrics of a privacy run)
        G = self.operator(P).transpose(0, 2, 1).reshape(n * 4, 4)
        span = (n - 1) * self.stride
        for a in range(span, T, 2048):
            b = min(T, a + 2048)
            idx = np.arange(a, b)[:, None] - self.stride * np.arange(n)[None, :]
            out[a:b] = m[idx].reshape(b - a, n * 4) @ G
        # The first steps: the fit of the samples there are (step k has k // stride + 1 of them), all at
        # once: N_k = sum_j<cnt P_j^T P_j, and rhs_k = sum_j<cnt P_j^T m_(k - stride j) a sample j at a time.
        first = min(span, T)
        out[: min(self.stride, first)] = m[: min(self.stride, first)]  # one sample: it is its own fit
        if first > self.stride:
            cnt = np.arange(first) // self.stride + 1
            normal = np.cumsum(np.einsum("nji,njk->nik", P, P), axis=0)  # (n, 4, 4) N for cnt = 1..n
            rhs = np.zeros((first, 4))
            for j in range(int(cnt[-1])):
                a = self.stride * j  # the steps that have sample j, each at k - a
                rhs[a:first] += m[: first - a] @ P[j]
            k = np.arange(self.stride, first)
            out[k] = np.linalg.solve(normal[cnt[k] - 1], rhs[k, :, None])[:, :, 0]
        return out


@dataclass
class ShapeFit:
    """Fits the private trajectory plus one bump (or bump train) of the family (6) (module docstring).

    Where the scheme keeps a shape parameter secret (None in :class:`PublicKnowledge`), the grid covers
    ``lengths`` [s] and ``sharpness_grid``.
    """

    public: PublicKnowledge
    fit_window: float = 10.0  # [s]
    update: float = 0.5  # [s] between fits
    stride: int = 10
    start_step: float = 0.2  # [s] grid step of window starts / train phases
    lengths: tuple[float, ...] = (2.0, 4.0, 6.0, 9.0)
    sharpness_grid: tuple[float, ...] = (0.01, 0.02, 0.04)
    name: str = "shape_fit"
    fits: int = field(default=0, init=False)

    def _candidates(self, t: np.ndarray, t_end: float) -> np.ndarray:
        """(G, n) candidate mask shapes at the window's sample times t (descending from t_end)."""
        pub = self.public
        zero_mean = pub.shape == "zero_mean_bump"
        sharp = (pub.sharpness,) if pub.sharpness is not None else self.sharpness_grid
        out = []
        single = [L for L in ((pub.window, pub.threat_window) if pub.window else self.lengths) if L]
        t = np.ascontiguousarray(t, dtype=float)
        for s in sharp:
            # (compiled: the formulas of bump and zero_mean_bump, which cost 10x more here in numpy's
            # broadcasting of a few hundred small grids per run)
            s = float(s)
            consts = zero_mean_constants(s) if zero_mean else (0.0, 1.0)
            for L in single:
                t0 = np.arange(t_end - self.fit_window - L, t_end, self.start_step)
                out.append(bump_grid(t, t0, float(L), s, zero_mean, *consts))
            if pub.period and pub.window:
                # the periodic train with its public period and window, over a grid of phases
                ph = np.arange(0.0, pub.period, self.start_step)
                out.append(
                    bump_train_grid(t, ph, float(pub.period), float(pub.window), s, zero_mean, *consts)
                )
        return np.vstack(out)

    def estimate(self, m: np.ndarray) -> np.ndarray:
        m = np.asarray(m, float)
        pub = self.public
        T = m.shape[0]
        n = max(3, int(round(self.fit_window / (pub.dt * self.stride))))
        P = _back_maps(pub, n, self.stride)
        N0 = np.einsum("nji,njk->ik", P, P)
        every = max(1, int(round(self.update / pub.dt)))
        span = (n - 1) * self.stride
        out = m.copy()
        phi = pub.step
        x = None
        for k in range(T):
            if k >= span and (k - span) % every == 0:
                x = self._fit(m, k, n, P, N0)
            elif x is not None:
                x = phi @ x
            if x is not None:
                out[k] = x
        return out

    def _fit(self, m: np.ndarray, k: int, n: int, P: np.ndarray, N0: np.ndarray) -> np.ndarray:
        """x at step k from the window ending there: the best of no mask and every candidate shape."""
        self.fits += 1
        dt = self.public.dt
        idx = k - self.stride * np.arange(n)
        y = m[idx]  # (n, 4)
        t = idx * dt
        B = self._candidates(t, k * dt)  # (G, n)
        r0 = np.einsum("nji,nj->i", P, y)  # sum P_i^T y_i
        yy = float(np.einsum("nj,nj->", y, y))
        x0 = np.linalg.solve(N0, r0)
        best_rss, best_x = yy - r0 @ x0, x0
        keep = np.einsum("gn,gn->g", B, B) > 1e-12
        B = B[keep]
        if B.shape[0]:
            # normal equations of [P_i, b_i I] (x, a): [[N0, S^T], [S, bb I]] and [r0, sum b_i y_i]
            S = np.einsum("gn,nij->gij", B, P)  # sum b_i P_i (G, 4, 4)
            bb = np.einsum("gn,gn->g", B, B)
            by = B @ y  # (G, 4)
            G = B.shape[0]
            Nm = np.zeros((G, 8, 8))
            Nm[:, :4, :4] = N0
            Nm[:, :4, 4:] = np.transpose(S, (0, 2, 1))
            Nm[:, 4:, :4] = S
            Nm[:, 4:, 4:] = bb[:, None, None] * np.eye(4)
            rhs = np.concatenate([np.broadcast_to(r0, (G, 4)), by], axis=1)
            sol = np.linalg.solve(Nm, rhs[:, :, None])[:, :, 0]
            rss = yy - np.einsum("gi,gi->g", rhs, sol)
            g = int(np.argmin(rss))
            if rss[g] < best_rss:
                best_x = sol[g, :4]
        return best_x


@dataclass
class Colluding:
    """Combines k tapped streams (the target's first) as the module docstring says."""

    public: PublicKnowledge
    k: int = 3
    threshold: float = 0.02  # [m/s]
    smooth: float = 0.2  # [s]
    name: str = "colluding"

    def links(self, target: int) -> list[int]:
        """The senders tapped: the target, then up to k - 1 of the senders it listens to (public graph)."""
        ins = sorted({a for a, b in self.public.edges if b == target and a != target})
        return [target, *ins[: max(0, self.k - 1)]]

    def estimate_many(self, streams: Sequence[np.ndarray]) -> np.ndarray:
        """(T, 4) estimates of the first stream's private value from the (T, 4) streams."""
        ms = [np.asarray(s, float) for s in streams]
        det = Gap(self.public, self.threshold, self.smooth)  # per stream: each sender has its own phase
        clean = np.stack([det.clean(s) for s in ms])  # (k, T)
        stack = np.stack(ms)  # (k, T, 4)
        cnt = clean.sum(axis=0)
        mean_clean = np.einsum("kt,kti->ti", clean, stack) / np.maximum(cnt, 1)[:, None]
        est = _carry(self.public, np.where((cnt > 0)[:, None], mean_clean, ms[0]), cnt > 0)
        return est

    def estimate(self, m: np.ndarray) -> np.ndarray:
        return self.estimate_many([m])


def public_knowledge(scenario: Scenario) -> PublicKnowledge:
    """What a scenario makes public about its masks: the scheme, and for ``ipp`` and ``periodic`` the
    bump family, the window and period, and with the paper preset also the sharpness and the windows'
    start (mP, mP + W), up to a clock tolerance; the keyed preset keeps those two secret."""
    p = scenario.privacy
    index = {n: i for i, n in enumerate([LEADER, *scenario.agent_names])}
    edges = tuple((index[a], index[b]) for a, b in scenario.graph.edges)
    A, _ = leader_matrices(scenario.leader.omega)
    dt = scenario.run.control_dt
    k = scenario.observer.gain if scenario.observer.kind == "distributed" else None
    if p.scheme in ("ipp", "periodic"):
        threat = p.threat_window if p.scheme == "ipp" else None
        # keyed: the sharpness and the windows' phase are the team's secret (hmas_mj.cyber.comms)
        sharp, phase = (None, None) if p.preset == "keyed" else (p.sharpness, 0.0)
        tol = scenario.comms.clock_offset
        return PublicKnowledge(
            dt, A, p.scheme, "bump", sharp, p.window, p.period, phase, tol, threat, edges, observer_gain=k
        )
    if p.scheme == "modal":
        return PublicKnowledge(
            dt, A, p.scheme, edges=edges, observer_gain=k, segment=p.segment, blend=p.blend
        )
    return PublicKnowledge(dt, A, p.scheme, edges=edges, observer_gain=k)


def _rmse(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))) if err.size else float("nan")


def watched_leader(positions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T, 2) the prior: the leader's position as anyone watching the robots infers it, with no message
    read, the mean over the agents of p_i - f_i(t) [m]. ``positions`` (T, N, 2) the agents' (x, y),
    ``offsets`` (T, N, 2) their formation offsets f_i (the mission's published shape; for the paper's
    rings they sum to zero and the team's centroid needs none of them). Every agent's private value
    eta^_j is within centimetres of the leader, and the formation tracks the leader to its formation
    error: no mask hides from a watcher more than that."""
    return (positions - offsets).mean(axis=1)


def evaluate(
    scenario: Scenario,
    wire_sent: np.ndarray,
    wire_decoded: np.ndarray,
    estimates: np.ndarray,
    window: np.ndarray,
    watched: np.ndarray | None = None,
) -> dict[str, Any]:
    """Every configured eavesdropper against every tapped agent and every legitimate receiver of it.

    Args:
        wire_sent: (T, N + 1, 4) every sender's messages (row 0 the leader); wire_decoded: (T, E, 4) what
            each edge's receiver holds; estimates: (T, N, 4) the agents' private values eta^_j.
        window: (T,) the evaluation steps (errata 22); the attackers run causally over the whole run.
        watched: (T, 2) the prior (:func:`watched_leader`), or None.

    Returns the ``privacy.eavesdroppers`` block of metrics.json: per attacker and tapped agent its RMSE
    against the private value [m] and the privacy gain against its weakest receiver (the one whose own
    decoding error is largest), and per attacker the smallest gain over the tapped agents. With the prior:
    per tapped agent the prior's RMSE against the private value (``prior_rmse``), and per attacker its
    *secrecy*, attacker RMSE / prior RMSE (below 1: the wire tells the attacker more than watching the
    robots does; at or above 1 it adds nothing a watcher lacks), with the smallest over the tapped agents.
    With ``comms.auth = "aes_gcm"`` the wire carries ciphertext only: no attacker reads a value, and
    their best estimate is the prior (``encrypted``: the attackers are not run).
    """
    p = scenario.privacy
    names = list(scenario.agent_names)
    public = public_knowledge(scenario)
    receivers = {n: {} for n in p.tapped}
    out: dict[str, Any] = {"tapped": list(p.tapped), "attackers": {}, "neighbour_rmse": receivers}
    prior: dict[str, float] = {}
    if watched is not None:
        for name in p.tapped:
            private = estimates[:, names.index(name)]
            prior[name] = _rmse((np.pad(watched, ((0, 0), (0, 2))) - private)[window])
        out["prior"] = {
            "estimator": "watched: the agents' mean position less their formation offsets",
            "prior_rmse": prior,
            "min_prior_rmse": min(prior.values()) if prior else None,
        }
    encrypted = scenario.comms.auth != "none"
    out["encrypted"] = encrypted
    sender = np.array([e[0] for e in public.edges])
    recv = np.array([e[1] for e in public.edges])
    for name in p.tapped:
        j = names.index(name) + 1
        private = estimates[:, j - 1]
        for e in np.nonzero(sender == j)[0]:
            rname = ([LEADER, *names])[recv[e]]
            receivers[name][rname] = _rmse((wire_decoded[:, e] - private)[window])
    for att in () if encrypted else p.attackers:
        params = {"k": p.colluding_links} if att == "colluding" else {}
        a = make_attacker(att, public, p.attacker_params.get(att.rpartition(":")[2]), **params)
        rm = {}
        for name in p.tapped:
            j = names.index(name) + 1
            rm[name] = _rmse((_attack(a, wire_sent, j, watched) - estimates[:, j - 1])[window])
        out["attackers"][att] = _scores(rm, receivers, prior)
    return out


def _attack(a: Attacker, wire_sent: np.ndarray, j: int, watched: np.ndarray | None) -> np.ndarray:
    """(T, 4) attacker a's estimates of sender j's private value from the streams it taps."""
    from hmas_mj.cyber.inversion import Inversion

    if isinstance(a, Inversion):
        return a.estimate_many([wire_sent[:, s] for s in a.links(j)], watched)
    if isinstance(a, Colluding):
        return a.estimate_many([wire_sent[:, s] for s in a.links(j)])
    return a.estimate(wire_sent[:, j])


def _scores(rm: dict[str, float], receivers: dict[str, dict[str, float]],
            prior: dict[str, float]) -> dict[str, Any]:  # fmt: skip
    """One attacker's block: its RMSE per tapped agent, the gain against each one's weakest receiver,
    the secrecy against the prior (where there is one), and the smallest of each."""
    gains = {}
    for name, err in rm.items():
        worst = max(receivers[name].values(), default=float("nan"))
        gains[name] = err / worst if worst > 0 else None
    valid = [g for g in gains.values() if g is not None]
    out: dict[str, Any] = {
        "attacker_rmse": rm,
        "privacy_gain": gains,
        "min_privacy_gain": min(valid) if valid else None,
        "min_attacker_rmse": min(rm.values()) if rm else None,
    }
    if prior:
        secrecy = {n: rm[n] / prior[n] if prior[n] > 0 else None for n in rm}
        ok = [v for v in secrecy.values() if v is not None]
        out["secrecy"] = secrecy
        out["min_secrecy"] = min(ok) if ok else None
    return out


class Attacker(Protocol):
    """What :func:`evaluate` asks of an eavesdropper: built as ``Name(public)`` from
    :class:`PublicKnowledge` alone (never the scenario, the channel or a key), it turns one tapped stream
    into estimates of the sender's private value, causally (estimate k from messages 0..k)."""

    def estimate(self, m: np.ndarray) -> np.ndarray:
        """(T, 4) estimates from the (T, 4) tapped stream m."""
        ...


def make_attacker(
    name: str, public: PublicKnowledge, plugin_params: Mapping[str, Any] | None = None, **params: float
) -> Attacker:
    """The eavesdropper called ``name`` (one of :data:`ATTACKERS`, with its ``params``, or a plug-in's
    import path ``package.module:Name``, built as ``Name(public)``, with ``params=`` its checked
    ``plugin_params`` (``privacy.attacker_params.Name``) where it declares a ``Params`` dataclass)."""
    if is_import_path(name):
        if params:
            raise ValueError(
                f"a plug-in attacker takes its parameters as plugin_params, not {sorted(params)}"
            )
        cls = load_plugin(name, "privacy.attackers", "the scenario")
        where = f"privacy.attacker_params.{name.rpartition(':')[2]}"
        attacker = build_plugin(cls, (public,), plugin_params or {}, where, "the scenario")
        if not callable(getattr(attacker, "estimate", None)):
            raise ScenarioError(f"privacy.attackers: {name} has no estimate(m)")
        return attacker
    from hmas_mj.cyber.inversion import Inversion

    cls = {"naive": Naive, "gap": Gap, "model_fit": ModelFit, "shape_fit": ShapeFit, "colluding": Colluding,
           "inversion": Inversion}  # fmt: skip
    if name not in cls:
        raise ValueError(f"unknown eavesdropper '{name}'; known: {', '.join(ATTACKERS)}")
    known = {f.name for f in dataclasses.fields(cls[name]) if f.init} - {"public", "name"}
    bad = set(params) - known
    if bad:
        raise ValueError(
            f"eavesdropper '{name}': unknown parameter(s) {sorted(bad)}; allowed: {sorted(known)}"
        )
    return cls[name](public, **params)


__all__ = [
    "ATTACKERS",
    "Attacker",
    "Colluding",
    "Gap",
    "ModelFit",
    "Naive",
    "PublicKnowledge",
    "ShapeFit",
    "evaluate",
    "make_attacker",
    "public_knowledge",
    "residual_rate",
]


def check_attackers(scenario: Scenario) -> None:
    """Build every plug-in attacker ``privacy.attackers`` names, raising ScenarioError on a bad one (they
    run after the run: a wrong import path must be found before it, not after minutes of simulation)."""
    p = scenario.privacy
    plugins = [a for a in p.attackers if is_import_path(a)]
    if p.tapped and plugins:
        public = public_knowledge(scenario)
        for name in plugins:
            make_attacker(name, public, p.attacker_params.get(name.rpartition(":")[2]))
