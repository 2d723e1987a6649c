"""The wire, message by message: authenticated encryption (``comms.auth``) and active attacks on links
(``[[attacks]]``).

Where neither is configured, :class:`hmas_mj.cyber.comms.Channel` delivers every edge's message as one
array operation and this module is not used. Otherwise each sender's message becomes a packet and every
edge's receiver takes the packets that reach it in order, keeping the last it accepts:

* **Authentication** (``comms.auth = "aes_gcm"``): each sender j seals its message of control step k with
  AES-256-GCM under the team's group key (the ``cryptography`` package). The 12-byte header (sender
  index, u32; step counter k, u64; little-endian) is both the nonce and the associated data, so a nonce
  never repeats under one key while each sender seals one message per step (the deterministic
  construction of NIST SP 800-38D, 8.2.1), and a receiver rejects a packet whose tag fails (forged or
  modified) or whose counter is not above the last it accepted on that edge (a replay). The plaintext is
  the message's float64 bytes: a receiver decodes it bit for bit.
  Key distribution: the group key is assumed pre-shared among the leader and the agents before the
  mission, out of band, and unknown to every attacker; this testbed draws a fresh 256-bit key per run
  from the operating system (no result depends on its value: a wrong tag fails with probability
  1 - 2^-128).
* **Attacks** (one table each, on one graph edge and a time window [start, stop) [s]):

  - ``inject``: after the genuine packet the attacker sends a forged one carrying the genuine message plus
    ``offset`` [m] on its position (false data injection, the attacker reads the plaintext wire); under
    authentication it cannot read or seal, and sends the genuine packet with its position bytes altered.
  - ``replay``: after the genuine packet the attacker re-sends the packet it recorded on that edge
    ``delay`` [s] earlier (valid under authentication, and rejected there by its stale counter).
  - ``jam``: the genuine packet is lost with probability ``loss`` (bursts of loss; no authentication
    prevents it: the receiver holds its last message, as on any loss).

  Without authentication the receiver accepts every packet, so a forged or replayed one overrides the
  genuine message of that step; with it, both are rejected and counted, and the run is the clean run's
  bit for bit (tests/test_link_security.py).
"""

from __future__ import annotations

import os
import struct
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM

from hmas_mj.config.scenario import LEADER, AttackConfig, Scenario

_HEADER = struct.Struct("<IQ")  # sender index, step counter: the 96-bit nonce and the associated data


@dataclass(frozen=True)
class Packet:
    """One message on the wire: the header (sender, step counter) and the body (the float64 plaintext, or
    its AES-GCM ciphertext and 16-byte tag)."""

    sender: int
    counter: int
    body: bytes


@dataclass
class _Attack:
    """An attack resolved against the channel's edges, with its counters."""

    spec: AttackConfig
    edge: int
    start: int  # first control step of the window
    stop: int  # first control step after it
    delay: int  # replay: its age in control steps
    offset: np.ndarray  # inject: (4,) added to the message [m, m, m/s, m/s]
    recorded: deque[Packet] = field(default_factory=deque)  # replay: the last `delay` packets, oldest first
    sent: int = 0  # packets the attacker put on the wire (inject, replay)
    accepted: int = 0  # of them, taken by the receiver
    rejected_tag: int = 0  # refused: authentication tag failed
    rejected_replay: int = 0  # refused: counter not fresh
    jammed: int = 0  # genuine packets lost to the jam

    def summary(self) -> dict[str, object]:
        a = self.spec
        out: dict[str, object] = {
            "kind": a.kind, "link": list(a.link), "start": a.start, "stop": a.stop, "sent": self.sent,
            "accepted": self.accepted, "rejected_tag": self.rejected_tag,
            "rejected_replay": self.rejected_replay,
        }  # fmt: skip
        if a.kind == "inject":
            out["offset"] = list(a.offset)
        elif a.kind == "replay":
            out["delay"] = a.delay
        else:
            out["loss"], out["jammed"] = a.loss, self.jammed
        return out


class Wire:
    """Packet-level delivery for a channel with authentication or attacks (module docstring)."""

    def __init__(self, scenario: Scenario, sender: np.ndarray, receiver: np.ndarray,
                 rng: np.random.Generator) -> None:  # fmt: skip
        """
        Args:
            sender, receiver: (E,) each edge's sender (0 the leader) and receiver (1..N).
            rng: the attacks' own stream (the jams' losses): other streams are not shifted by it.
        """
        self.sender, self.receiver = sender, receiver
        self.aead = AESGCM(os.urandom(32)) if scenario.comms.auth == "aes_gcm" else None
        self.last = np.full(sender.size, -1, dtype=np.int64)  # last counter accepted per edge (auth)
        self.rng = rng
        dt = scenario.run.control_dt
        names = [LEADER, *scenario.agent_names]
        edges = {
            (names[int(a)], names[int(b)]): e for e, (a, b) in enumerate(zip(sender, receiver, strict=True))
        }
        self.attacks = [
            _Attack(
                a,
                edges[a.link],
                _step(a.start, dt),
                _step(a.stop, dt),
                max(1, _step(a.delay, dt)),
                np.array([*a.offset, 0.0, 0.0]),
            )
            for a in scenario.attacks
        ]
        for a in self.attacks:
            a.recorded = deque(maxlen=a.delay)
        self.sealed = 0
        self.rejected_tag = 0
        self.rejected_replay = 0

    # ---- sealing ----------------------------------------------------------------------------------------

    def seal(self, sender: int, counter: int, value: np.ndarray) -> Packet:
        """Sender's message of step ``counter`` as it goes on the wire."""
        plain = np.ascontiguousarray(value, dtype=np.float64).tobytes()
        if self.aead is None:
            return Packet(sender, counter, plain)
        header = _HEADER.pack(sender, counter)
        self.sealed += 1
        return Packet(sender, counter, self.aead.encrypt(header, plain, header))

    def open(self, edge: int, packet: Packet) -> tuple[np.ndarray | None, str]:
        """What edge's receiver makes of a packet: (the message, "ok"), or (None, "tag" / "replay")."""
        if self.aead is None:
            return np.frombuffer(packet.body, dtype=np.float64).copy(), "ok"
        header = _HEADER.pack(packet.sender, packet.counter)
        try:
            plain = self.aead.decrypt(header, packet.body, header)
        except InvalidTag:
            self.rejected_tag += 1
            return None, "tag"
        if packet.sender != self.sender[edge] or packet.counter <= self.last[edge]:
            self.rejected_replay += 1
            return None, "replay"
        self.last[edge] = packet.counter
        return np.frombuffer(plain, dtype=np.float64).copy(), "ok"

    # ---- the step ---------------------------------------------------------------------------------------

    def deliver(self, k: int, sent: np.ndarray, lost: np.ndarray,
                informed: bool = False) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Step k's delivery: sent (S, 4) the senders' messages, lost (E,) the Bernoulli losses (a jam adds
        its own, in place). ``informed``: the first step, when every genuine packet arrives.
        Returns (E, 4) the message each receiver accepted last (rows without one: zeros) and (E,)
        whether it accepted one."""
        packets = [self.seal(j, k, sent[j]) for j in range(sent.shape[0])]  # broadcast: one per sender
        active = [a for a in self.attacks if a.start <= k < a.stop]
        for a in active:
            if a.spec.kind == "jam" and not informed and self.rng.random() < a.spec.loss:
                a.jammed += int(not lost[a.edge])
                lost[a.edge] = True
        value = np.zeros((self.sender.size, 4))
        arrived = np.zeros(self.sender.size, dtype=bool)
        for e in range(self.sender.size):
            queue: list[tuple[Packet, _Attack | None]] = []
            if informed or not lost[e]:
                queue.append((packets[self.sender[e]], None))
            for a in active:
                if a.edge == e and a.spec.kind != "jam":
                    forged = self._forge(a, packets[self.sender[e]])
                    if forged is not None:
                        a.sent += 1
                        queue.append((forged, a))
            for pkt, by in queue:
                msg, verdict = self.open(e, pkt)
                if by is not None:
                    by.accepted += verdict == "ok"
                    by.rejected_tag += verdict == "tag"
                    by.rejected_replay += verdict == "replay"
                if msg is not None:
                    value[e], arrived[e] = msg, True
        for a in self.attacks:  # a replay attacker records its edge's packets from the first step on
            if a.spec.kind == "replay":
                a.recorded.append(packets[self.sender[a.edge]])
        return value, arrived

    def _forge(self, a: _Attack, genuine: Packet) -> Packet | None:
        """The attacker's packet on its edge this step (None: nothing to replay yet)."""
        if a.spec.kind == "replay":
            return a.recorded[0] if len(a.recorded) == a.delay else None  # step k - delay's
        if self.aead is None:  # it reads the plaintext and shifts the position
            value = np.frombuffer(genuine.body, dtype=np.float64) + a.offset
            return Packet(genuine.sender, genuine.counter, value.tobytes())
        # it can neither read nor seal: the genuine ciphertext with the position's bytes flipped
        body = bytearray(genuine.body)
        for b in range(0, 16):
            body[b] ^= 0x5A
        return Packet(genuine.sender, genuine.counter, bytes(body))

    def summary(self) -> dict[str, object]:
        """The counters for metrics.json (``comms.auth`` and ``comms.attacks``)."""
        return {
            "auth": {
                "scheme": "aes_gcm" if self.aead is not None else "none",
                "sealed": self.sealed,
                "rejected_tag": self.rejected_tag,
                "rejected_replay": self.rejected_replay,
            },
            "attacks": [a.summary() for a in self.attacks],
        }


def _step(t: float, dt: float) -> int:
    return int(round(t / dt))
