"""Imperfect obstacle sensing (``[sensing]``; docs/sensing.md): noisy, delayed, range-limited positions,
estimated by a Kalman filter per obstacle.

Each control step every obstacle within ``range`` of some agent is measured: its true position plus
white noise of ``noise_std`` per axis (seeded). A measurement reaches the controllers ``latency`` seconds
later. The filter runs on the measurement's time line, a constant-velocity (``cv``, state p, v) or
constant-acceleration (``ca``, p, v, a) model per axis driven by white acceleration (or jerk) of spectral
density ``process_noise``, and its estimate is predicted forward over the latency to the current step.
The controllers get that prediction in place of the scripted motion (position, velocity, and for ``ca``
the acceleration; higher derivatives zero) and two margins per body, which make the rows measurement-
robust (docs/sensing.md, "Robust margins"):

    eps_p = k sigma_p + 0.5 a_max L^2      [m]    added to the barrier distance
    eps_v = k sigma_v + a_max L            [m/s]  (``robust``) the rows and the backup gate take the body
                                                   eps_v faster towards the agent than estimated

with k = ``margin_sigmas``, sigma_p, sigma_v the predicted position and velocity standard deviations
(one axis, sqrt(P_pp), sqrt(P_vv)), L the latency and a_max = ``accel_bound`` what the body may
accelerate beyond the filter's model over the latency. A track no agent measures any more coasts until
its sigma_p passes ``coast_sigma_max``; then it is dropped (no row) until the body is measured again.

The team shares one track per obstacle (measurements from any agent in range): the agents pool what
they see, as over a local link. An obstacle no agent has measured yet is placed far outside every
sensing radius. By default neighbouring agents are not filtered: they broadcast their own state. With
``neighbours = "measured"`` each agent is tracked the same way, measured by the others (never by itself):
its neighbours' rows use the track's estimate and inflation, its own rows its exact state
(docs/sensing.md).
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache

import numpy as np

from hmas_mj.config.scenario import SensingConfig
from hmas_mj.errors import ScenarioError

NOISE_FLOOR = 1e-3  # [m]
UNSEEN = 1e6  # [m] where an obstacle nobody has measured yet is reported (outside any sensing radius)
INITIAL_SPEED_STD = 5.0  # [m/s] prior on a new track's velocity (and 5 m/s^2 on its acceleration)


def kinematic_model(order: int, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of a chain of ``order`` integrators per axis (2: p, v; 3: p, v, a) over ``dt`` [s], driven
    by white noise of spectral density q on the last state (the exact discretisation)."""
    F = np.eye(order)
    for k in range(1, order):
        F += np.diag(np.full(order - k, dt**k / np.prod(np.arange(1, k + 1))), k)
    # Q_ij = q dt^(2n - 1 - i - j) / ((n - 1 - i)! (n - 1 - j)! (2n - 1 - i - j)), n = order
    n = order
    Q = np.empty((n, n))
    fact = [1.0, 1.0, 2.0, 6.0]
    for i in range(n):
        for j in range(n):
            e = 2 * n - 1 - i - j
            Q[i, j] = q * dt**e / (fact[n - 1 - i] * fact[n - 1 - j] * e)
    return F, Q


class ObstacleFilter:
    """Kalman filters for K obstacles, both axes at once (they share the model and the noise).

    With ``of_agents`` the K tracked bodies are the N agents themselves (``neighbours = "measured"``): body
    k is measured only by the other agents, so a lone agent (no other within ``range``) is not measured.
    """

    def __init__(
        self,
        cfg: SensingConfig,
        n_obstacles: int,
        dt: float,
        rng: np.random.Generator,
        of_agents: bool = False,
    ):
        self.cfg = cfg
        self.of_agents = of_agents
        steps = cfg.latency / dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ScenarioError(
                f"sensing.latency: {cfg.latency} s is not a whole number of run.control_dt = {dt} s steps"
            )
        self.delay = round(steps)
        self.order = 2 if cfg.filter == "cv" else 3
        self.F, self.Q = kinematic_model(self.order, dt, cfg.process_noise)
        self.F_ahead, self.Q_ahead = kinematic_model(self.order, self.delay * dt, cfg.process_noise)
        self.R = max(cfg.noise_std, NOISE_FLOOR) ** 2  # a floor keeps a noise-free filter well posed
        self.rng = rng
        K = n_obstacles
        self.x = np.zeros((K, self.order, 2))  # per obstacle: (p, v[, a]) x (x, y)
        self.P = np.zeros((K, self.order, self.order))
        self.started = np.zeros(K, dtype=bool)
        self._queue: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._measured = np.zeros(K, dtype=bool)  # the bodies the last filtered measurement saw
        self.sigma = np.zeros(K)  # [m] predicted position std of the last step
        self.sigma_v = np.zeros(K)  # [m/s] predicted velocity std of the last step
        self.speed_margin = np.zeros(K)  # [m/s] eps_v of the last step (zero unless ``robust``)
        lat = self.delay * dt
        self._lag_p = 0.5 * cfg.accel_bound * lat**2  # [m] what an unmodelled acceleration adds over L
        self._lag_v = cfg.accel_bound * lat  # [m/s]
        self.dropped = 0  # tracks dropped after coasting past coast_sigma_max
        self._inflation_max = 0.0
        self._speed_margin_max = 0.0
        self.estimate = np.zeros((K, 5, 2))  # the last step's estimated motion
        self._err_sq, self._err_max, self._err_n, self._sigma_sum = 0.0, 0.0, 0, 0.0

    def step(self, truth: np.ndarray, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step: measure (K, 2) true positions from (N, 2) agent positions, update, predict.

        Returns the (K, 5, 2) estimated motion the controllers use (position and derivatives) and the
        (K,) barrier inflation eps_p [m]; eps_v [m/s] is left in :attr:`speed_margin`."""
        K = truth.shape[0]
        seen = np.ones(K, dtype=bool)
        if self.cfg.range is not None:
            dist = np.linalg.norm(truth[:, None] - agents[None], axis=2)
            if self.of_agents:  # an agent does not measure itself
                np.fill_diagonal(dist, np.inf)
            seen = dist.min(axis=1, initial=np.inf) <= self.cfg.range
        z = truth + self.rng.normal(scale=self.cfg.noise_std, size=truth.shape)
        self._queue.append((z, seen))
        if len(self._queue) > self.delay:
            self._filter(*self._queue.popleft())
        # predict over the latency to now
        x = np.einsum("ij,kjd->kid", self.F_ahead, self.x)
        P = self.F_ahead @ self.P @ self.F_ahead.T + self.Q_ahead
        sigma = np.sqrt(np.maximum(P[:, 0, 0], 0.0))
        # A coasting track (nobody measures it) is dropped once its sigma passes the cap: its inflation
        # would otherwise grow without bound and push the agents away from a phantom.
        stale = self.started & (sigma > self.cfg.coast_sigma_max) & ~self._measured
        if stale.any():
            self.started &= ~stale
            self.dropped += int(stale.sum())
        est = np.zeros((K, 5, 2))
        est[:, : self.order] = x
        est[~self.started, 0] = UNSEEN
        est[~self.started, 1:] = 0.0
        self.sigma = sigma
        self.sigma_v = np.sqrt(np.maximum(P[:, 1, 1], 0.0))
        self.estimate = est  # this step's, as the controllers get it
        err = np.linalg.norm(est[self.started, 0] - truth[self.started], axis=1)
        self._err_sq += float(np.sum(err**2))
        self._err_max = max(self._err_max, float(err.max(initial=0.0)))
        self._err_n += err.size
        self._sigma_sum += float(self.sigma[self.started].sum())
        k = self.cfg.margin_sigmas
        grow = np.where(self.started, k * self.sigma + self._lag_p, 0.0)
        if self.cfg.robust:
            self.speed_margin = np.where(self.started, k * self.sigma_v + self._lag_v, 0.0)
        self._inflation_max = max(self._inflation_max, float(grow.max(initial=0.0)))
        self._speed_margin_max = max(self._speed_margin_max, float(self.speed_margin.max(initial=0.0)))
        return est, grow

    def summary(self) -> dict[str, float | int | None]:
        """metrics.json's ``obstacle_sensing`` (or ``neighbour_sensing``): the estimate's error against the
        true position [m] over every step and body with a track, and the mean predicted sigma (one axis)
        [m]."""
        n = self._err_n
        return {
            "estimate_rmse": float(np.sqrt(self._err_sq / n)) if n else None,
            "estimate_error_max": self._err_max if n else None,
            "sigma_mean": self._sigma_sum / n if n else None,
            "tracked_steps": n,
            "inflation_max": self._inflation_max,  # [m] the largest eps_p any track had
            "speed_margin_max": self._speed_margin_max,  # [m/s] the largest eps_v (0 unless robust)
            "tracks_dropped": self.dropped,  # coasting tracks dropped at coast_sigma_max
        }

    def _filter(self, z: np.ndarray, seen: np.ndarray) -> None:
        """Advance the measurement time line one step: predict every track, update those measured."""
        F, Q = self.F, self.Q
        self._measured = seen.copy()
        go = self.started
        self.x[go] = np.einsum("ij,kjd->kid", F, self.x[go])
        self.P[go] = F @ self.P[go] @ F.T + Q
        new = seen & ~go
        if new.any():  # a first sighting starts a track at the measurement, at rest, with a wide prior
            self.x[new] = 0.0
            self.x[new, 0] = z[new]
            prior = [max(self.R, 1e-12), INITIAL_SPEED_STD**2, INITIAL_SPEED_STD**2][: self.order]
            self.P[new] = np.diag(prior)
            self.started |= new
        upd = seen & go
        if upd.any():
            P = self.P[upd]
            gain = P[:, :, 0] / (P[:, 0, 0] + self.R)[:, None]  # (m, order)
            innov = z[upd] - self.x[upd, 0]  # (m, 2)
            self.x[upd] += gain[:, :, None] * innov[:, None, :]
            self.P[upd] = P - gain[:, :, None] * P[:, None, 0, :]


def make_obstacle_filter(
    cfg: SensingConfig, n_obstacles: int, dt: float, rng: np.random.Generator
) -> ObstacleFilter | None:
    """The filter when ``[sensing]`` asks for imperfect sensing; None: the exact scripted motion."""
    if n_obstacles == 0 or cfg.exact:
        return None
    return ObstacleFilter(cfg, n_obstacles, dt, rng)


def make_neighbour_filter(
    cfg: SensingConfig, n_agents: int, dt: float, rng: np.random.Generator
) -> ObstacleFilter | None:
    """The agents' tracks when ``neighbours = "measured"`` and sensing is imperfect; None: each agent's own
    broadcast state."""
    if cfg.neighbours != "measured" or n_agents < 2 or cfg.exact:
        return None
    return ObstacleFilter(cfg, n_agents, dt, rng, of_agents=True)


@lru_cache(maxsize=32)
def track_margins(cfg: SensingConfig, dt: float, seconds: float = 60.0) -> tuple[float, float, float]:
    """What a new track's margins settle to, from the filter's own covariance recursion (it does not
    depend on the measurements): (eps_p, eps_v) in steady state [m], [m/s], and the time [s] from the
    first measurement's arrival until eps_v is within twice its steady value (the feasibility envelope
    adds it to the reaction lag). A body measured every step is assumed."""
    f = ObstacleFilter(cfg, 1, dt, np.random.default_rng(0))
    here = np.zeros((1, 2))
    trace: list[tuple[float, float]] = []
    for _ in range(int(round(seconds / dt))):
        grow = f.step(here, here)[1]
        if f.started[0]:
            speed = cfg.margin_sigmas * f.sigma_v[0] + f._lag_v
            trace.append((float(grow[0]), float(speed)))
    eps_p, eps_v = trace[-1]
    settle = next(k for k, (_, v) in enumerate(trace) if v <= 2.0 * eps_v) * dt
    return eps_p, eps_v, settle
