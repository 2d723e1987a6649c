"""Exponential control barrier functions (ECBF) for agent pairs and obstacles: one interface for all rows.

Every barrier is h = |p_i - p_o|^2 - D^2 >= 0 between agent i and another body o (a same-layer agent or an
obstacle), differentiated along the relative motion until agent i's input appears. With relative position
dp, velocity dv, acceleration da, jerk dj (errata 14-16):

    h    = dp.dp - D^2
    h'   = 2 dp.dv
    h''  = 2 dv.dv + 2 dp.da
    h''' = 6 dv.da + 2 dp.dj
    h''''= 6 da.da + 8 dv.dj + 2 dp.ds

UAV (relative degree 4): da = G theta_i - a_o, dj = G q_i - j_o, ds = G F_i u_i - s_o, where a neighbour UAV
contributes (a_o, j_o, s_o) = (G theta_j, G q_j, G F_j u_j). UGV (relative degree 2): da = u_i - a_o.

The ECBF condition h^(r) >= -K H, H = [h, h', ..., h^(r-1)], with K from the poles (errata 17), becomes for
agent i the row

    -c^T u_i <= d_io (drift + K H)

where c^T u_i is the part of h^(r) that is agent i's input (UAV: 2 dp^T G F_i u_i, UGV: 2 dp^T u_i), the
drift collects every known term, and d_io = u_i_max / (u_i_max + u_j_max) splits an agent pair's condition
between the two agents (26)-(27), d_io = 1 for an obstacle. A neighbour's own input is its share, not
agent i's: it is left out of agent i's row.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from math import comb

import numpy as np


def ecbf_gains(poles: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """K = [k_0, ..., k_{r-1}] of prod (s + p_k) = s^r + k_{r-1} s^{r-1} + ... + k_0.

    Args:
        poles: the positive numbers p_k (the closed-loop poles are -p_k, real and Hurwitz).

    ``numpy.poly`` returns the coefficients highest power first, so the result is the reversed tail.
    """
    p = np.asarray(poles, dtype=float)
    if p.ndim != 1 or p.size == 0 or np.any(p <= 0):
        raise ValueError(f"ECBF poles must be positive reals (poles at -p), got {list(p)}")
    coeffs = np.poly(-p)  # [1, k_{r-1}, ..., k_0]
    return coeffs[:0:-1].copy()


def psi_functions(H: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """psi_0 = h, psi_k = psi_{k-1}' + p_k psi_{k-1}, for k < r, from H = [h, h', ..., h^(r-1)] (..., r).

    The ECBF keeps h >= 0 from a state where every psi_k >= 0 (errata 17). Returns (..., r) psi_0..psi_{r-1}.
    """
    r = H.shape[-1]
    # psi_k = sum_m e_{k,m} h^(m): multiply the polynomial prod_{l<=k} (s + p_l) into H.
    out = np.empty_like(H)
    out[..., 0] = H[..., 0]
    for k, c in enumerate(_psi_coefficients(tuple(float(p) for p in poles[: r - 1])), start=1):
        out[..., k] = H[..., : k + 1] @ c[::-1]  # (the reversed view, as numpy's matmul was always given)
    return out


@functools.lru_cache(maxsize=64)
def _psi_coefficients(poles: tuple[float, ...]) -> tuple[np.ndarray, ...]:
    """The coefficients (highest power first) of prod_{l<=k} (s + p_l), k = 1..len(poles): a step checks
    rows with the same few pole sets again and again, and numpy's polymul costs more than the product it
    feeds."""
    coeffs, out = np.array([1.0]), []
    for p in poles:
        coeffs = np.polymul(coeffs, [1.0, p])
        coeffs.flags.writeable = False  # shared by every call
        out.append(coeffs)
    return tuple(out)


PSI_POLE_MARGIN = 1.5  # per-row poles: this times the slowest pole that keeps psi_k >= 0 at entry
PSI_POLE_FLOOR = 0.5  # ... and never slower than this [1/s]


def repeated_pole_gains(p: np.ndarray, r: int) -> np.ndarray:
    """(m, r) ECBF gains K of (s + p)^r per row: k_j = C(r, j) p^(r - j), j = 0..r-1 (errata 17's order)."""
    p = np.asarray(p, float)[:, None]
    j = np.arange(r)
    return np.array([comb(r, int(k)) for k in j])[None, :] * p ** (r - j)[None, :]


def slowest_safe_pole(H: np.ndarray, hi: float = 50.0, iterations: int = 40) -> np.ndarray:
    """(m,) the smallest repeated pole p with every psi_k = sum_q C(k, q) p^(k - q) h^(q) >= 0, k < r, for
    rows H = [h, h', ..., h^(r-1)] (errata 17; 0 where psi holds for any p, ``hi`` where none up to it does).

    Each psi_k is a polynomial in p with leading coefficient h, so for h > 0 it holds for p large enough;
    bisection finds the threshold (exactly where each psi_k changes sign once on (0, hi)).
    """
    m, r = H.shape

    def ok(p: np.ndarray) -> np.ndarray:
        good = H[:, 0] >= 0
        for k in range(1, r):
            psi = sum(comb(k, q) * p ** (k - q) * H[:, q] for q in range(k + 1))
            good &= psi >= 0
        return good

    lo, top = np.zeros(m), np.full(m, hi)
    fine = ok(np.full(m, 1e-9))
    for _ in range(iterations):
        mid = 0.5 * (lo + top)
        good = ok(mid)
        top = np.where(good, mid, top)
        lo = np.where(good, lo, mid)
    return np.where(fine, 0.0, top)


def repole_rows(
    H: np.ndarray, share: np.ndarray, b: np.ndarray, rows: np.ndarray, poles: np.ndarray, K: np.ndarray
) -> int:
    """Errata 17 used, not only counted: of the ``rows`` (indices into H (m, r), share (m,), b (m,)), those
    with h > 0 and some psi_k < 0 at the configured ``poles`` (gains K) take the repeated pole 1.05 times
    the slowest that makes every psi_k >= 0, where that is faster than the configured ones; b moves to
    that pole's gains, in place (b = share (drift + K H)). Returns how many rows changed.

    A row whose psi_k are negative promises nothing about h (an obstacle that turned at the agent, or one
    first seen too close): with the configured poles the QP may then ask for no input at all while the
    distance closes (examples/unseen/mixed6_orbiting_and_zigzag.toml, docs/safety_campaign.md).
    """
    if rows.size == 0:
        return 0
    Hr = H[rows]
    bad = np.any(psi_functions(Hr, poles) < 0, axis=1) & (Hr[:, 0] > 0)
    if not bad.any():
        return 0
    rows, Hr = rows[bad], Hr[bad]
    pole = 1.05 * slowest_safe_pole(Hr)
    faster = pole > poles.max()
    if not faster.any():
        return 0
    rows, Hr, pole = rows[faster], Hr[faster], pole[faster]
    gains = repeated_pole_gains(pole, H.shape[1])
    b[rows] += share[rows] * np.einsum("ij,ij->i", gains - K, Hr)
    return int(rows.size)


@dataclass
class BarrierRows:
    """Rows a . u_i <= b for a set of (agent, other) pairs, with their barrier values.

    Attributes:
        agent: (m,) scenario index of the agent whose input the row constrains.
        other: (m,) index of the other body: an agent index, or ``n_agents + k`` for obstacle k.
        a: (m, 2) row coefficients on u_i.
        b: (m,) right-hand side.
        h: (m,) barrier value |dp|^2 - D^2 [m^2].
        slot: (m,) each row's place among its agent's barrier rows in the QP (None: not placed).
    """

    agent: np.ndarray
    other: np.ndarray
    a: np.ndarray
    b: np.ndarray
    h: np.ndarray
    slot: np.ndarray | None = None

    @staticmethod
    def empty() -> BarrierRows:
        z = np.zeros(0, dtype=int)
        return BarrierRows(z, z.copy(), np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    @staticmethod
    def concat(parts: list[BarrierRows]) -> BarrierRows:
        return BarrierRows(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in ("agent", "other", "a", "b", "h"))
        )


def uav_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    da: np.ndarray,
    dj: np.ndarray,
    s_known: np.ndarray,
    GF: np.ndarray,
    D: np.ndarray,
    K: np.ndarray,
    share: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative-degree-4 rows for m UAV pairs.

    Args:
        dp, dv, da, dj: (m, 2) relative position, velocity, acceleration, jerk (agent minus other).
        s_known: (m, 2) the known part of the relative snap ds beyond agent i's own G F_i u_i
            (minus the obstacle's snap; zero for a neighbour, whose input is its own share).
        GF: (2,) diagonal of G F_i.
        D: (m,) safe distances [m].
        K: (4,) ECBF gains, or (m, 4) one set per row.
        share: (m,) d_io.

    Returns:
        a (m, 2), b (m,), H (m, 4).
    """
    H = np.empty((dp.shape[0], 4))
    H[:, 0] = dot2(dp, dp) - D**2
    H[:, 1] = 2 * dot2(dp, dv)
    H[:, 2] = 2 * dot2(dv, dv) + 2 * dot2(dp, da)
    H[:, 3] = 6 * dot2(dv, da) + 2 * dot2(dp, dj)
    drift = 6 * dot2(da, da) + 8 * dot2(dv, dj) + 2 * dot2(dp, s_known)
    a = -2 * dp * GF
    b = share * (drift + _gain(H, K))
    return a, b, H


def ugv_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    a_known: np.ndarray,
    D: np.ndarray,
    K: np.ndarray,
    share: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative-degree-2 rows for m UGV pairs: -2 dp^T u_i <= d (2 |dv|^2 + 2 dp.a_known + K H).

    ``a_known`` is the known part of the relative acceleration beyond u_i (minus the obstacle's
    acceleration; zero for a neighbour).
    """
    H = np.empty((dp.shape[0], 2))
    H[:, 0] = dot2(dp, dp) - D**2
    H[:, 1] = 2 * dot2(dp, dv)
    drift = 2 * dot2(dv, dv) + 2 * dot2(dp, a_known)
    return -2 * dp, share * (drift + _gain(H, K)), H


def braking_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    a_known: np.ndarray,
    D: np.ndarray,
    accel: np.ndarray,
    gamma: float,
    share: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Braking-distance rows for m double-integrator pairs (Wang, Ames and Egerstedt, T-RO 2017).

    With d = |dp|, n = dp / d and the radial rate s = n.dv, the barrier

        h_b = sqrt(2 a (d - D)) + s   >= 0

    says the pair can still stop closing before d = D by braking at a [m/s^2] (a = a_i + a_j for two
    agents that both brake, a_i for an obstacle that does not). It has relative degree 1:

        h_b' = a s / sqrt(2 a (d - D)) + (|dv|^2 - s^2) / d + n.(u_i - a_o)

    and the row h_b' >= -gamma h_b, split by ``share``, is -n^T u_i <= d (gamma h_b + the known terms).
    Unlike |dp|^2 - D^2 with fixed poles, it asks for braking exactly when the limit a requires it, so it
    is safe under that limit from every state with h_b >= 0 (and fails, usefully, when a is overstated).

    Returns a (m, 2), b (m,), h_b (m,).
    """
    d = np.sqrt(dot2(dp, dp))
    n = dp / np.maximum(d, 1e-9)[:, None]
    s = dot2(n, dv)
    gap = np.maximum(d - D, 1e-6)
    root = np.sqrt(2 * accel * gap)
    hb = root + s
    known = accel * s / root + (dot2(dv, dv) - s * s) / np.maximum(d, 1e-9) + dot2(n, a_known)
    return -n, share * (known + gamma * hb), hb


def cone_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    a_known: np.ndarray,
    D: np.ndarray,
    gamma: float,
    share: np.ndarray,
    horizon: float = np.inf,
    speed_floor: float = 0.1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision-cone rows for m double-integrator pairs (the C3BF of Thontepu et al., 2023).

    With q = sqrt(|dp|^2 - D^2) and the floored speed w = sqrt(|dv|^2 + speed_floor^2), the barrier

        h_c = dp.dv + w q   >= 0

    says the relative velocity points outside the cone of half-angle asin(D / |dp|) around the other
    body (for |dv| >> speed_floor; the floor keeps it smooth at dv = 0, where a pair at rest is safe,
    and still gives dp.dv >= 0 at |dp| = D). It has relative degree 1:

        h_c' = |dv|^2 + w dp.dv / q + c.(u_i + a_known),   c = dp + (q / w) dv,

    (``a_known``: the relative acceleration beyond u_i, minus the obstacle's), so the row
    h_c' >= -gamma h_c, split by ``share``, is -c^T u_i <= d (gamma h_c + the known terms). A finite
    ``horizon`` T [s] adds (|dp|^2 - D^2) / T to h_c (and 2 dp.dv / T to h_c'): a pair far outside its
    distance is then safe whatever its heading, and the cone binds only as it comes near (our addition,
    not in the C3BF paper).
    Unlike the distance barriers its gradient in u leans toward the relative velocity: it steers the
    relative velocity out of the cone instead of braking along the line of sight (in the exact head-on,
    dv parallel to dp, c lies on the line of sight and it too asks to brake).

    Returns a (m, 2), b (m,), h_c (m,).
    """
    q = np.sqrt(np.maximum(dot2(dp, dp) - D * D, 1e-6))
    w = np.sqrt(dot2(dv, dv) + speed_floor * speed_floor)
    pv = dot2(dp, dv)
    hc = pv + w * q + q * q / horizon
    c = dp + (q / w)[:, None] * dv
    known = dot2(dv, dv) + w * pv / q + dot2(c, a_known) + 2 * pv / horizon
    return -c, share * (known + gamma * hc), hc


def dot2(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (m, 2) arrays (cheaper than einsum at these sizes)."""
    return x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1]


def _gain(H: np.ndarray, K: np.ndarray) -> np.ndarray:
    """K H per row, for one gain vector (r,) or one per row (m, r)."""
    return H @ K if K.ndim == 1 else np.einsum("ij,ij->i", H, K)
