"""The smooth bumps the mask schemes are built from: the bump (6) with the sharpness of errata 19,
b(t) = exp(r / ((T0 - t)(T1 - t))) on (T0, T1), zero elsewhere, r = ``sharpness`` * L^2 for a window of
length L (peak exp(-4 sharpness)); its zero-mean variant; the periodic bump; a C-infinity step."""

from __future__ import annotations

import functools

import numpy as np
from numba import njit


def _flat(*arrays: np.ndarray | float) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """The broadcast shape of the arguments and each one broadcast to it, flattened (float64)."""
    parts = np.broadcast_arrays(*(np.asarray(a, float) for a in arrays))
    return parts[0].shape, [np.ravel(a) for a in parts]


def bump(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float) -> np.ndarray:
    """The smooth bump (6) of peak exp(-4 sharpness): exp(r / ((t0 - t)(t1 - t))), r = sharpness L^2.

    Every argument broadcasts; zero outside (t0, t1) (and wherever t1 <= t0).
    """
    shape, (t, t0, t1) = _flat(t, t0, t1)
    return bump_1d(t, t0, t1, float(sharpness)).reshape(shape)


# The masks are evaluated for every sender at every control step: compiled loops over the senders instead
# of a dozen numpy calls on arrays of a few elements (the same operations in the same order, so the same
# IEEE results as the formulas above written in numpy).


@njit(cache=True, nogil=True)
def bump_at(t: float, t0: float, t1: float, sharpness: float) -> float:
    """:func:`bump` at one time."""
    if t > t0 and t < t1:
        L = t1 - t0
        return np.exp(sharpness * L * L / ((t0 - t) * (t1 - t)))
    return 0.0


@njit(cache=True, nogil=True)
def zero_mean_at(t: float, t0: float, t1: float, sharpness: float, c: float, scale: float) -> float:
    """:func:`zero_mean_bump` at one time, with its constants (:func:`zero_mean_constants`)."""
    b = bump_at(t, t0, t1, sharpness)
    if b > 0:
        x = (t - 0.5 * (t0 + t1)) / (t1 - t0)
        return b * (1.0 - c * x * x) * scale
    return b * scale  # (zero, as the numpy formula's b (1 - c 0) scale)


@njit(cache=True, nogil=True)
def bump_1d(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float) -> np.ndarray:
    """:func:`bump` on 1-D arrays of one length."""
    out = np.empty(t.shape[0])
    for i in range(t.shape[0]):
        out[i] = bump_at(t[i], t0[i], t1[i], sharpness)
    return out


@njit(cache=True, nogil=True)
def zero_mean_bump_1d(
    t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float, c: float, scale: float
) -> np.ndarray:
    """:func:`zero_mean_bump` on 1-D arrays, with its constants (:func:`zero_mean_constants`)."""
    out = np.empty(t.shape[0])
    for i in range(t.shape[0]):
        out[i] = zero_mean_at(t[i], t0[i], t1[i], sharpness, c, scale)
    return out


@njit(cache=True, nogil=True)
def _shape_at(
    t: float, t0: float, t1: float, sharpness: float, zero_mean: bool, c: float, scale: float
) -> float:
    return zero_mean_at(t, t0, t1, sharpness, c, scale) if zero_mean else bump_at(t, t0, t1, sharpness)


@njit(cache=True, nogil=True)
def bump_grid(
    t: np.ndarray, t0: np.ndarray, length: float, sharpness: float, zero_mean: bool, c: float, scale: float
) -> np.ndarray:
    """(G, n) :func:`bump` (or, with ``zero_mean``, :func:`zero_mean_bump` of constants c, scale) of the
    windows (t0[g], t0[g] + length) at the times t: ``bump(t[None], t0[:, None], t0[:, None] + length)``."""
    out = np.empty((t0.shape[0], t.shape[0]))
    for g in range(t0.shape[0]):
        t1 = t0[g] + length
        for i in range(t.shape[0]):
            out[g, i] = _shape_at(t[i], t0[g], t1, sharpness, zero_mean, c, scale)
    return out


@njit(cache=True, nogil=True)
def bump_train_grid(
    t: np.ndarray, phases: np.ndarray, period: float, window: float, sharpness: float, zero_mean: bool,
    c: float, scale: float,
) -> np.ndarray:  # fmt: skip
    """(G, n) the bump over the periodic windows (mP, mP + window) of local times t - phases[g], as
    ``local = t[None] - phases[:, None]; start = floor(local / period) period; bump(local, start, start +
    window)`` computes it."""
    out = np.empty((phases.shape[0], t.shape[0]))
    for g in range(phases.shape[0]):
        for i in range(t.shape[0]):
            local = t[i] - phases[g]
            start = np.floor(local / period) * period
            out[g, i] = _shape_at(local, start, start + window, sharpness, zero_mean, c, scale)
    return out


@njit(cache=True, nogil=True)
def periodic_bump_1d(t_local: np.ndarray, period: float, window: float, sharpness: float) -> np.ndarray:
    """:func:`periodic_bump` on a 1-D array."""
    out = np.empty(t_local.shape[0])
    for i in range(t_local.shape[0]):
        start = np.floor(t_local[i] / period) * period
        out[i] = bump_at(t_local[i], start, start + window, sharpness)
    return out


@njit(cache=True, nogil=True)
def periodic_mask(
    t: float, scales: np.ndarray, mu: np.ndarray, tau: np.ndarray, phase: float, period: float, window: float,
    sharpness: float,
) -> np.ndarray:  # fmt: skip
    """(n + 1, 4) c_j mu b_P(t + tau_j - phase) for every sender j (the ``periodic`` scheme's masks)."""
    b = periodic_bump_1d(t + tau - phase, period, window, sharpness)
    out = np.empty((tau.shape[0], mu.shape[0]))
    for j in range(tau.shape[0]):
        for k in range(mu.shape[0]):
            out[j, k] = scales[j] * mu[k] * b[j]
    return out


def zero_mean_bump(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, sharpness: float) -> np.ndarray:
    """The bump (6) reshaped so that its integral and its first moment over the window vanish.

    b(t) (1 - c x^2), x = (t - t_mid) / L, with c = int b / int b x^2 over the window, scaled so that its
    largest magnitude equals the bump's peak exp(-4 sharpness) (|delta| <= |mu| still holds). It is as smooth
    as (6) and vanishes with every derivative at both ends. A pulse w(t) drives the observer's slow modes
    mostly through int w and int (t - t_mid) w; with both zero, a window that nobody decodes leaves the
    estimates almost where it found them (the remedy for the bias of threat windows, docs/cyber_layer.md).
    """
    c, scale = zero_mean_constants(sharpness)
    shape, (t, t0, t1) = _flat(t, t0, t1)  # (windows not open yet have t0 = -inf: zero there)
    return zero_mean_bump_1d(t, t0, t1, float(sharpness), c, scale).reshape(shape)


@functools.cache
def zero_mean_constants(sharpness: float) -> tuple[float, float]:
    """(c, scale) of :func:`zero_mean_bump` for one sharpness, by quadrature on the unit window."""
    x = np.linspace(-0.5, 0.5, 20001)[1:-1]
    b = np.exp(sharpness / (x * x - 0.25))  # the bump (6) on a window of length 1, centred
    c = float(np.trapezoid(b, x) / np.trapezoid(b * x * x, x))
    return c, float(np.exp(-4 * sharpness) / np.abs(b * (1 - c * x * x)).max())


# A bump whose peak is below this fraction of its amplitude masks nothing (and its quadrature underflows).
MIN_PEAK = 1e-12


def smooth_step(x: np.ndarray) -> np.ndarray:
    """A C-infinity step from 0 at x <= 0 to 1 at x >= 1 (f(x) / (f(x) + f(1 - x)), f(x) = exp(-1/x))."""
    x = np.clip(np.asarray(x, float), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        f = np.where(x > 0, np.exp(-1.0 / np.where(x > 0, x, 1.0)), 0.0)
        g = np.where(x < 1, np.exp(-1.0 / np.where(x < 1, 1.0 - x, 1.0)), 0.0)
    return f / (f + g)


def periodic_bump(t_local: np.ndarray, period: float, window: float, sharpness: float) -> np.ndarray:
    """b_P: the bump over the periodic windows (mP, mP + window), m = 0, 1, ..., at local times t."""
    shape, (t,) = _flat(t_local)
    return periodic_bump_1d(t, float(period), float(window), float(sharpness)).reshape(shape)
