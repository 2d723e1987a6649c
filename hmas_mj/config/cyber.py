"""The cyber layer's keys: the channel (``[comms]``), active attacks (``[[attacks]]``) and the message
masks with their eavesdroppers (``[privacy]``), each declared once with its check, default and doc."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hmas_mj.config.checks import (
    builtin_or_import,
    fraction_below_one,
    identifier,
    link_pair,
    name_list,
    nonneg,
    nonneg_int,
    number,
    one_of,
    options_list,
    positive,
    positive_int,
    positive_probability,
    probability,
    scale_list,
    table_of_values,
    tables_by_name,
    vector,
    within,
)
from hmas_mj.config.fields import key as key_  # (PrivacyConfig has a key named "key")

PRIVACY_SCHEMES = ("none", "ipp", "periodic", "vanishing", "permanent", "noise", "modal", "dp")
# hmas_mj.cyber.eavesdroppers (and hmas_mj.cyber.inversion)
ATTACKERS = ("naive", "gap", "model_fit", "shape_fit", "colluding", "inversion")
COMMS_AUTH = ("none", "aes_gcm")
ATTACK_KINDS = ("inject", "replay", "jam")


@dataclass(frozen=True, kw_only=True)
class CommsConfig:
    """Channel: Bernoulli loss rates per link and control step, receiver clock offset [s], and the
    messages' authentication (``"aes_gcm"``: sealed with a group key; hmas_mj.cyber.link_security)."""

    loss_leader: float = key_(
        probability,
        0.0,
        "Bernoulli loss rate per leader -> follower link and control step",
    )
    loss_follower: float = key_(probability, 0.0, "... per follower -> follower link")
    clock_offset: float = key_(
        nonneg,
        0.0,
        "[s] agents' clocks are offset uniformly in [-this, +this] (seeded)",
    )
    hold: str = key_(
        one_of(("model", "zero_order")),
        "model",
        'a held message evolves with the leader model | "zero_order": kept constant',
    )
    auth: str = key_(
        one_of(COMMS_AUTH),
        "none",
        '"aes_gcm": every message sealed with AES-256-GCM under a group key; forged, modified and '
        "replayed packets are refused (docs/channel_attacks.md)",
    )


@dataclass(frozen=True, kw_only=True)
class AttackConfig:
    """An active attack on one graph edge ``link`` = (sender, receiver) over [start, stop) [s]
    (hmas_mj.cyber.link_security; docs/channel_attacks.md): ``inject`` adds ``offset`` [m] to the
    message's position, ``replay`` re-sends the edge's packet of ``delay`` [s] earlier, ``jam`` loses the
    genuine one with probability ``loss``."""

    kind: str = key_(
        one_of(ATTACK_KINDS),
        doc='"inject": adds offset to the message | "replay": re-sends the link\'s packet of delay s '
        'earlier | "jam": loses the genuine packet with probability loss',
    )
    link: tuple[str, str] = key_(link_pair, doc="[sender, receiver]: an edge of [graph]")
    start: float = key_(nonneg, doc="[s] the window [start, stop)")
    stop: float = key_(positive, doc="[s]")
    offset: tuple[float, float] = key_(vector(2), (0.0, 0.0), "inject: [m] added to the message's position")
    delay: float = key_(positive, 10.0, "replay: [s] age of the re-sent packet")
    loss: float = key_(positive_probability, 1.0, "jam: probability in (0, 1] that a genuine packet is lost")


@dataclass(frozen=True, kw_only=True)
class PrivacyConfig:
    """Message masking and the eavesdroppers measuring it (docs/privacy.md, docs/cyber_layer.md)."""

    scheme: str = key_(
        builtin_or_import(PRIVACY_SCHEMES),
        "none",
        '"none" | "ipp" | "periodic" | "vanishing" | "permanent" | "noise" | "modal" | "dp" (a file '
        'without it gets no masks; the paper\'s design is "ipp", which every shipped paper-team '
        'scenario sets; the swarms set "periodic") or a plug-in\'s import path "package.module:Name" '
        "(hmas_mj/cyber/masks)",
    )
    amplitude: tuple[float, float] = key_(
        vector(2, nonneg),
        (0.87, 0.06),
        "mu: mask amplitude (position, velocity parts)",
    )
    sharpness: float = key_(positive, 0.02, "r as a fraction of the window length squared")
    period: float = key_(positive, 10.0, "[s]")
    window: float = key_(positive, 9.0, "[s], at most the period")
    threat_threshold: float = key_(
        positive,
        15.0,
        "h0 [m^2]: a threat window opens when the agent's smallest barrier h is below",
    )
    threat_window: float = key_(positive, 4.0, "[s]")
    eavesdrop: str | None = key_(
        identifier,
        None,
        "tapped agent (optional): Table I's naive attacker on it, first receiver",
    )
    scales: tuple[float, ...] | None = key_(
        scale_list,
        None,
        "c_j, leader first (default: these for six agents; for another team size 1.0 for the leader "
        "and 0.8 ... 1.2 evenly over the agents)",
    )
    decay: float = key_(positive, 0.05, '[1/s] of the "vanishing" mask')
    noise_std: tuple[float, float] = key_(
        vector(2, nonneg),
        (0.5, 0.05),
        'of the "noise" scheme (position, velocity parts)',
    )
    threat_directions: str = key_(
        one_of(("aligned", "spread")),
        "spread",
        'threat masks turned per agent so that windows opened together cancel | "aligned": all '
        'along mu, as printed (docs/cyber_layer.md, "Threat windows")',
    )
    threat_shape: str = key_(
        one_of(("zero_mean", "bump")),
        "zero_mean",
        "threat-window shape: the bump (6) reshaped so its integral and first moment vanish "
        '(receivers cannot decode these windows) | "bump": (6) as printed',
    )
    tapped: tuple[str, ...] = key_(
        name_list,
        (),
        'agents tapped in turn by the eavesdropper family (default: [eavesdrop]; ["all"])',
    )
    attackers: tuple[str, ...] = key_(
        options_list(ATTACKERS, plugins=True),
        ATTACKERS,
        'which eavesdroppers (docs/privacy.md; "inversion" taps the agent\'s link and every link '
        'into it); "package.module:Name" adds a plug-in (examples/aligned_mean.py)',
    )
    colluding_links: int = key_(
        positive_int,
        3,
        "links the colluding eavesdropper taps (the target's and k - 1 it listens to)",
    )
    preset: str = key_(
        one_of(("paper", "keyed")),
        "paper",
        'mask constants: the calibration of errata 20 | "keyed": drawn from `key` (docs/privacy.md)',
    )
    key: int = key_(
        nonneg_int,
        0,
        "seed of the keyed mask parameters and of the modal pads (independent of run.seed)",
    )
    scale_spread: float = key_(
        fraction_below_one,
        0.2,
        "keyed scales c_j ~ U[1 - spread, 1 + spread]; the naive gain is at least (1 - s) / (2 s)",
    )
    segment: float = key_(positive, 10.0, '[s] the "modal" scheme\'s pad length')
    blend: float = key_(positive, 2.0, "[s] ... and its smooth change to the next pad (at most `segment`)")
    dp_epsilon: float = key_(
        positive,
        1.0,
        '"dp": the (epsilon, delta) budget over the run for each agent\'s initial',
    )
    dp_delta: float = key_(
        within(number, lambda x: 0.0 < x < 1.0, "a probability in (0, 1)"),
        1e-5,
        'estimate (docs/privacy.md, "A differentially private observer")',
    )
    dp_sensitivity: float = key_(
        positive,
        0.5,
        "[m] how far two adjacent initial estimates may differ, in |(p, v / omega)|",
    )
    dp_decay: float = key_(positive, 1.0, "[1/s] the noise's decay rate (below the observer's k d_min)")
    threat_rows: str = key_(
        one_of(("all", "obstacles")),
        "obstacles",
        "the rows whose h opens a threat window: the obstacles' alone (a neighbour is cooperative: "
        'the pair rows handle it) | "all": every barrier row, as the paper\'s h(x) reads '
        '(docs/cyber_layer.md, "Which rows trigger"); a plug-in controller that fills only its '
        "record's min_h triggers on that",
    )
    scheme_params: dict[str, Any] = key_(
        table_of_values,
        {},
        "a plug-in mask scheme's own parameters (`[privacy.scheme_params]`), checked by its `Params` "
        "(docs/howto/plugins.md); a built-in scheme takes none",
    )
    attacker_params: dict[str, dict[str, Any]] = key_(
        tables_by_name,
        {},
        "plug-in attackers' own parameters, a table per attacker named by its class "
        "(`[privacy.attacker_params.AlignedMean]`), each checked by that class's `Params`",
    )
