"""Mask schemes: what each sender adds to its message, delta_j(t), and what each receiver subtracts.

A scheme is built once per run as ``Scheme(ctx)`` from the :class:`MaskContext` (the constants the
channel draws for every scheme: mu, the scales, the windows' phase, the sharpness, the clocks, and the
key's random stream) and meets the :class:`MaskScheme` protocol. ``privacy.scheme`` names a built-in
(one module each in this package) or a plug-in's import path ``"package.module:Name"``.

Built-ins:

* ``none`` (:mod:`.none`): delta = 0.
* ``ipp`` (:mod:`.ipp`, the paper's intermittent privacy-preserving mechanism): ``periodic`` plus each
  agent's own threat-triggered windows (opened when its smallest barrier value falls below h0).
* ``periodic`` (:mod:`.periodic`): the bump (6) over the periodic windows shared by the legitimate agents,
  which receivers subtract.
* ``vanishing`` (:mod:`.vanishing`), ``permanent`` (:mod:`.permanent`), ``noise`` (:mod:`.noise`): the
  comparison schemes of docs/privacy.md.
* ``modal`` (:mod:`.modal`, ours): a keyed pad in the span of the leader's modes, always on.
* ``dp`` (:mod:`.dp`): decaying Gaussian noise calibrated to an (epsilon, delta) over the run.

See :mod:`hmas_mj.cyber.comms` for the channel that applies them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hmas_mj.config.plugins import build_plugin, load_plugin
from hmas_mj.config.scenario import PrivacyConfig
from hmas_mj.errors import ScenarioError


@dataclass(frozen=True, eq=False)
class MaskContext:
    """What every scheme is built from (drawn by the channel, so all schemes share them).

    Attributes:
        privacy: the scenario's ``[privacy]`` table.
        n: agents (senders are the leader, 0, and agents 1..n).
        mu: (4,) mask amplitude (a_p, a_p, a_v, a_v), turned by the key under the ``keyed`` preset.
        scales: (n + 1,) each sender's scale c_j.
        phase: the periodic windows start at mP + phase [s] (local time).
        sharpness: the bump's sharpness (errata 19).
        tau: (n + 1,) each sender's clock offset [s].
        omega: the leader's angular rate [rad/s] (its model A^eta).
        horizon: the local times a scheme is asked for stay below this [s] (the run's duration plus
            twice the largest clock offset).
        key_rng: the key's own random stream, after the shared constants were drawn from it.
        noise_rng: the run's seeded stream for schemes that draw per message.
        source: the scenario file, for error messages.
        dt: the control step [s] (one message per sender per step).
        observer_gain: the observer's gain k of (10) (0: the agents run no distributed observer).
        in_degree: (n,) how many senders each agent hears (the graph), or None.
    """

    privacy: PrivacyConfig
    n: int
    mu: np.ndarray
    scales: np.ndarray
    phase: float
    sharpness: float
    tau: np.ndarray
    omega: float
    horizon: float
    key_rng: np.random.Generator
    noise_rng: np.random.Generator
    source: str
    dt: float = 0.01
    observer_gain: float = 0.0
    in_degree: np.ndarray | None = None


class MaskScheme(Protocol):
    """What the channel asks of a mask scheme, every control step."""

    def masks(self, t: float, min_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n + 1, 4) delta_j(t) of every sender (leader first) and (n,) which agents have a threat
        window open, given each agent's smallest barrier value h [m^2] (for threat-triggered schemes)."""
        ...

    def decode_offsets(self, t: float) -> np.ndarray:
        """(n + 1, 4) delta'_i(t): what each receiver subtracts from what arrives (zeros: nothing)."""
        ...


# name -> "module:Class" in this package
BUILT_IN = {
    "none": "none:NoMask",
    "ipp": "ipp:Ipp",
    "periodic": "periodic:Periodic",
    "vanishing": "vanishing:Vanishing",
    "permanent": "permanent:Permanent",
    "noise": "noise:WhiteNoise",
    "modal": "modal:Modal",
    "dp": "dp:GaussianDP",
}


def make_scheme(name: str, ctx: MaskContext) -> MaskScheme:
    """The scheme ``privacy.scheme`` names, built from ``ctx``."""
    path = f"{__name__}.{BUILT_IN[name]}" if name in BUILT_IN else name
    cls = load_plugin(path, "privacy.scheme", ctx.source)
    params = ctx.privacy.scheme_params if name not in BUILT_IN else {}
    scheme = build_plugin(cls, (ctx,), params, "privacy.scheme_params", ctx.source)
    for method in ("masks", "decode_offsets"):
        if not callable(getattr(scheme, method, None)):
            raise ScenarioError(
                f"{ctx.source}: privacy.scheme: {name} has no {method}() (the MaskScheme protocol)"
            )
    return scheme
