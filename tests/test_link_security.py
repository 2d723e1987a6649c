"""The wire packet by packet: AES-GCM authentication and the active attacks (hmas_mj.cyber.link_security)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import paper_raw
from hmas_mj.cyber.link_security import Packet, Wire
from hmas_mj.errors import ScenarioError
from hmas_mj.loading import parse_scenario
from hmas_mj.sim.runner import Simulation

LEADER_LINK = ["leader", "uav1"]


def _paper(duration: float = 6.0, auth: str = "none", attacks: list[dict] | None = None,
           scheme: str = "ipp", **comms: float):  # fmt: skip
    raw = paper_raw()
    raw.setdefault("privacy", {})["scheme"] = scheme
    raw["run"].update(duration=duration, eval_window=[0.0, duration])
    raw.setdefault("comms", {}).update(auth=auth, **comms)
    raw["output"] = {"rrd": False}
    if attacks:
        raw["attacks"] = attacks
    return parse_scenario(raw, source="test")


def _run(sc) -> tuple[Simulation, list[np.ndarray]]:
    """The run, and each step's message held on the leader -> uav1 edge (after the comms phase)."""
    sim = Simulation(sc)
    edge = [tuple(e) for e in sc.graph.edges].index(tuple(LEADER_LINK))
    held: list[np.ndarray] = []
    sim.add_hook("after_comms", lambda s, snap: held.append(snap.messages.decoded[edge].copy()))
    sim.run()
    return sim, held


def test_sealed_messages_decode_bit_for_bit_and_tampered_or_replayed_ones_are_refused() -> None:
    sc = _paper(auth="aes_gcm")
    sim = Simulation(sc)
    wire = sim.channel.wire
    value = np.array([1.0 / 3.0, -2.5e-17, np.pi, 7.0])
    pkt = wire.seal(0, 5, value)
    assert value.tobytes() not in pkt.body  # the plaintext is not on the wire
    got, verdict = wire.open(0, pkt)
    assert verdict == "ok" and got.tobytes() == value.tobytes()
    # the same packet again, and an older one: stale counters
    assert wire.open(0, pkt) == (None, "replay")
    assert wire.open(0, wire.seal(0, 4, value))[1] == "replay"
    # one flipped bit of the body, or a header that is not the one sealed (counter or sender), fails the tag
    body = bytearray(pkt.body)
    body[3] ^= 1
    assert wire.open(0, Packet(0, 6, bytes(body)))[1] == "tag"
    assert wire.open(0, Packet(0, 6, pkt.body))[1] == "tag"
    assert wire.open(0, Packet(1, 5, pkt.body))[1] == "tag"
    # a genuine packet of another sender, re-routed onto this edge, is refused as a replay
    assert wire.open(0, wire.seal(3, 9, value))[1] == "replay"
    assert wire.rejected_tag == 3 and wire.rejected_replay == 3


def test_false_data_injection_shifts_the_message_exactly_without_authentication_and_not_with_it() -> None:
    attack = {"kind": "inject", "link": LEADER_LINK, "start": 2.0, "stop": 4.0, "offset": [3.0, -1.0]}
    clean_sim, clean = _run(_paper())
    sim, held = _run(_paper(attacks=[attack]))
    k0, k1 = 200, 400
    # The leader's message is its own state (no masks): the receiver holds exactly eta + the offset.
    d = np.array(held) - np.array(clean)
    assert np.array_equal(d[:k0], np.zeros_like(d[:k0]))
    np.testing.assert_allclose(d[k0:k1], np.tile([3.0, -1.0, 0.0, 0.0], (k1 - k0, 1)), atol=1e-12)
    stats = sim.channel.security_summary()["attacks"][0]
    assert stats["sent"] == stats["accepted"] == k1 - k0
    # With authentication every forged packet is refused and the run is the clean one, bit for bit.
    auth, held_auth = _run(_paper(auth="aes_gcm", attacks=[attack]))
    clean_auth, _ = _run(_paper(auth="aes_gcm"))
    stats = auth.channel.security_summary()["attacks"][0]
    assert stats["accepted"] == 0 and stats["rejected_tag"] == stats["sent"] == k1 - k0
    assert np.array_equal(np.array(held_auth), np.array(clean))
    for a, b in ((auth, clean_sim), (clean_auth, clean_sim)):
        assert np.array_equal(a.trajectory.arrays()["positions"], b.trajectory.arrays()["positions"])


def test_replay_delivers_the_message_of_delay_earlier_and_authentication_refuses_it() -> None:
    attack = {"kind": "replay", "link": LEADER_LINK, "start": 3.0, "stop": 5.0, "delay": 1.5}
    clean_sim, clean = _run(_paper(scheme="none"))
    sim, held = _run(_paper(attacks=[attack], scheme="none"))
    k0, k1, d = 300, 500, 150
    held, clean = np.array(held), np.array(clean)
    # without masks the leader's message is its state: the receiver holds the state of 1.5 s before
    assert np.array_equal(held[k0:k1], clean[k0 - d : k1 - d])
    assert np.array_equal(held[:k0], clean[:k0])
    auth, held_auth = _run(_paper(auth="aes_gcm", attacks=[attack], scheme="none"))
    stats = auth.channel.security_summary()["attacks"][0]
    assert stats["rejected_replay"] == stats["sent"] == k1 - k0 and stats["accepted"] == 0
    assert np.array_equal(np.array(held_auth), clean)


def test_a_jam_loses_the_edges_packets_and_the_receiver_holds_them_with_the_model() -> None:
    attack = {"kind": "jam", "link": LEADER_LINK, "start": 1.0, "stop": 2.0}
    sim, held = _run(_paper(attacks=[attack]))
    _, clean = _run(_paper())
    held = np.array(held)
    step = sim.channel.hold_step
    for k in range(101, 200):  # held on with exp(A dt) from the last message of step 99
        np.testing.assert_allclose(held[k], step @ held[k - 1], atol=1e-12)
    assert not np.allclose(held[150], clean[99])  # (the hold evolves: a frozen copy would fail above)
    assert sim.channel.security_summary()["attacks"][0]["jammed"] == 100
    lost = sim.trajectory.arrays()["packets_lost"]
    edge = [tuple(e) for e in sim.scenario.graph.edges].index(tuple(LEADER_LINK))
    assert lost[100:200, edge].all() and not lost[:100, edge].any()


def test_a_partial_jam_is_the_same_for_the_same_seed_and_leaves_the_other_streams_alone() -> None:
    attack = {"kind": "jam", "link": LEADER_LINK, "start": 0.5, "stop": 3.0, "loss": 0.5}
    a, _ = _run(_paper(attacks=[attack], loss_follower=0.2))
    b, _ = _run(_paper(attacks=[attack], loss_follower=0.2))
    c, _ = _run(_paper(loss_follower=0.2))
    la, lb, lc = (s.trajectory.arrays()["packets_lost"] for s in (a, b, c))
    assert np.array_equal(la, lb)
    edge = [tuple(e) for e in a.scenario.graph.edges].index(tuple(LEADER_LINK))
    others = np.ones(la.shape[1], bool)
    others[edge] = False
    assert np.array_equal(la[:, others], lc[:, others])  # the Bernoulli losses elsewhere are unchanged
    jammed = la[50:300, edge].mean()
    assert 0.35 < jammed < 0.65  # 250 draws at 0.5: 4.7 sigma either side


@pytest.mark.parametrize(
    ("attack", "message"),
    [
        ({"kind": "inject", "link": ["uav1", "leader"], "start": 1.0, "stop": 2.0}, "not an edge of [graph]"),
        ({"kind": "inject", "link": LEADER_LINK, "start": 2.0, "stop": 2.0}, "must be after start"),
        ({"kind": "inject", "link": LEADER_LINK, "start": 9.0, "stop": 12.0}, "not before run.duration"),
        ({"kind": "spoof", "link": LEADER_LINK, "start": 1.0, "stop": 2.0}, "attacks[0].kind"),
        ({"kind": "jam", "link": LEADER_LINK, "start": 1.0, "stop": 2.0, "loss": 0.0}, "(0, 1]"),
        ({"kind": "replay", "link": LEADER_LINK, "start": 1.0, "stop": 2.0, "delay": 1e-3}, "control step"),
        ({"kind": "jam", "link": "leader", "start": 1.0, "stop": 2.0}, "[sender, receiver]"),
        ({"kind": "jam", "link": LEADER_LINK, "start": 1.0, "stop": 2.0, "offst": [1, 0]}, "unknown key"),
    ],
)
def test_bad_attacks_are_refused_naming_the_key(attack: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=None) as err:
        _paper(attacks=[attack])
    assert message in str(err.value)


def test_attacks_need_a_communicating_observer_and_auth_a_known_scheme() -> None:
    raw = paper_raw()
    raw["observer"] = {"kind": "true_leader"}
    raw["attacks"] = [{"kind": "jam", "link": LEADER_LINK, "start": 1.0, "stop": 2.0}]
    with pytest.raises(ScenarioError, match="sends no messages"):
        parse_scenario(raw)
    with pytest.raises(ScenarioError, match="comms.auth"):
        _paper(auth="rot13")


def test_wire_is_only_built_where_asked_for() -> None:
    assert Simulation(_paper()).channel.wire is None
    assert isinstance(Simulation(_paper(auth="aes_gcm")).channel.wire, Wire)
