"""``dp``: a differentially private observer, decaying Gaussian noise on every agent's message, in the line
of Huang, Mitra and Vaidya (ICDCN 2015, "Differentially private distributed optimization"; 2012 for
consensus) and Nozari, Tallapragada and Cortes (Automatica 2017, "Differentially private average
consensus"), who protect the agents' *initial* states with noise that decays faster than the algorithm
forgets them.

What it protects: each agent's initial leader estimate x_j(0), against Delta-adjacent alternatives
(``dp_sensitivity``, in the norm |(p, v / omega)|, in which the leader's model exp(A^eta t) is an
isometry). It does not protect the leader's trajectory, which every estimate converges to and which the
robots' formation shows anyway (docs/privacy.md, "the prior").

Mechanism. Agent j adds n_j(k) = sigma0 q^k (xi_1, xi_2, omega xi_3, omega xi_4), xi ~ N(0, I) fresh per
message, q = exp(-``dp_decay`` dt); the leader adds nothing (no initial estimate to protect) and nobody
subtracts. Accounting (adaptive composition of Gaussian mechanisms in zero-concentrated DP, Bun and
Steinke, TCC 2016): given every message before step k, x_j(k) depends on x_j(0) only through its own
term of the observer's exact update, a_j^k Phi^k x_j(0) with a_j = exp(-k_obs d_j dt) (d_j its in-degree;
every other term is a function of past messages), so message k's sensitivity is Delta a_j^k and

    rho_j = Delta^2 / (2 sigma0^2) sum_{k < K} (a_j / q)^(2k),   epsilon = rho + 2 sqrt(rho ln(1 / delta)),

over the run's K steps, worst over the agents (an eavesdropper on every link sees no more: each agent's
messages are its own mechanism, and the others' depend on x_j(0) only through its past messages). sigma0
is the smallest that meets ``dp_epsilon``; metrics.json reports the epsilon computed back from it
(``privacy.dp``). ``dp_decay`` must stay below k_obs d_j, or the sum grows with the run.

The guarantee is for the messages. The robots' motion depends on their estimates and is another channel,
which it does not cover: a watcher sees each agent's transient from its initial estimate.
"""

from __future__ import annotations

import math

import numpy as np

from hmas_mj.cyber.masks import MaskContext
from hmas_mj.cyber.masks.none import NoMask
from hmas_mj.errors import ScenarioError


def rho_for(epsilon: float, delta: float) -> float:
    """The zCDP budget rho whose (epsilon, delta)-DP conversion is ``epsilon``: the root of
    rho + 2 sqrt(rho ln(1 / delta)) = epsilon."""
    L = math.log(1.0 / delta)
    return (math.sqrt(L + epsilon) - math.sqrt(L)) ** 2


def epsilon_of(rho: float, delta: float) -> float:
    """(epsilon, delta)-DP of a rho-zCDP mechanism (Bun and Steinke 2016, Proposition 1.3)."""
    return rho + 2.0 * math.sqrt(rho * math.log(1.0 / delta))


def loss_sum(a: np.ndarray, q: float, steps: int) -> float:
    """max_j sum_{k < steps} (a_j / q)^(2k): the accumulated squared sensitivity per Delta^2 / sigma0^2."""
    r2 = (np.asarray(a, float) / q) ** 2
    if np.any(r2 >= 1.0):
        return float(np.max(np.where(r2 >= 1.0, steps, (1.0 - r2**steps) / (1.0 - r2))))
    return float(np.max((1.0 - r2**steps) / (1.0 - r2)))


class GaussianDP(NoMask):
    def __init__(self, ctx: MaskContext):
        super().__init__(ctx)
        p = ctx.privacy
        if ctx.observer_gain <= 0 or ctx.in_degree is None:
            raise ScenarioError(
                f'{ctx.source}: privacy.scheme = "dp" needs observer.kind = "distributed" (messages to noise)'
            )
        slowest = ctx.observer_gain * float(np.min(ctx.in_degree))
        if p.dp_decay >= slowest:
            raise ScenarioError(
                f"{ctx.source}: privacy.dp_decay: {p.dp_decay} /s is not below the observer's slowest "
                f"self-decay k d_min = {slowest:g} /s: the privacy loss would grow with the run; choose a "
                "smaller decay"
            )
        self.dt, self.omega, self.rng = ctx.dt, ctx.omega, ctx.noise_rng
        self.decay = p.dp_decay
        steps = int(math.ceil(ctx.horizon / ctx.dt)) + 1
        a = np.exp(-ctx.observer_gain * ctx.in_degree * ctx.dt)
        q = math.exp(-p.dp_decay * ctx.dt)
        S = loss_sum(a, q, steps)
        self.sigma0 = p.dp_sensitivity * math.sqrt(S / (2.0 * rho_for(p.dp_epsilon, p.dp_delta)))
        rho = p.dp_sensitivity**2 / (2.0 * self.sigma0**2) * S  # computed back from the sigma0 used
        self.accounting = {
            "epsilon": epsilon_of(rho, p.dp_delta),
            "delta": p.dp_delta,
            "rho": rho,
            "sensitivity": p.dp_sensitivity,
            "sigma0": self.sigma0,
            "decay": p.dp_decay,
            "steps": steps,
            "protects": "each agent's initial leader estimate, within dp_sensitivity in |(p, v / omega)|",
        }
        self._scale = np.array([1.0, 1.0, self.omega, self.omega])

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sigma = self.sigma0 * math.exp(-self.decay * t)
        out = np.zeros((self.n + 1, 4))
        out[1:] = self.rng.normal(size=(self.n, 4)) * (sigma * self._scale)
        return out, np.zeros(self.n, dtype=bool)
