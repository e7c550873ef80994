"""Pins vsa_arm_hw.bus.open_bus('udp_multicast'): a frame reaches every other bus on the
group with its id and data, and never comes back to the bus that sent it (the loop-back
datagram is skipped by its source port, as a CAN controller does not hand back its own);
GatedNetwork(notifier=False).receive(0) returns every frame already queued, in order,
reading past the bus's own frames between them (a reader that judges after draining
must not stop at the first of its own)."""

import os

import can

from vsa_arm_hw.bus import GatedNetwork, open_bus

GROUP = '239.74.163.11'


def test_udp_multicast_delivers_to_the_others_and_skips_its_own():
    port = 47000 + os.getpid() % 900
    a, b, c = (open_bus('udp_multicast', GROUP, port=port) for _ in range(3))
    try:
        a.send(can.Message(arbitration_id=0x201, data=b'\x01\x02', is_extended_id=False),
               timeout=0.01)
        for other in (b, c):
            got = other.recv(5.0)
            assert (got.arbitration_id, bytes(got.data)) == (0x201, b'\x01\x02')
        assert a.recv(0.2) is None
        b.send(can.Message(arbitration_id=0x181, data=b'\x03', is_extended_id=False))
        got = a.recv(5.0)
        assert (got.arbitration_id, bytes(got.data)) == (0x181, b'\x03')
        assert b.recv(0.2) is None
        assert c.recv(5.0).arbitration_id == 0x181
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_receive_drains_every_queued_frame_past_its_own():
    port = 47000 + (os.getpid() + 450) % 900
    a, b, c = (open_bus('udp_multicast', GROUP, port=port) for _ in range(3))
    network = GatedNetwork(a, notifier=False).connect()
    try:
        sent = []
        for k in range(3):                    # a's own, b's, a's own, b's, ...
            a.send(can.Message(arbitration_id=0x200 + k, data=b'', is_extended_id=False))
            b.send(can.Message(arbitration_id=0x180 + k, data=bytes([k]), is_extended_id=False))
            sent.append((0x180 + k, bytes([k])))
        seen = []
        while len(seen) < 6:                  # c has them all: so has a's socket
            msg = c.recv(5.0)
            assert msg is not None, seen
            seen.append(msg.arbitration_id)
        got = network.receive(0.0)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == sent
        assert network.receive(0.0) == []
    finally:
        for bus in (a, b, c):
            bus.shutdown()
