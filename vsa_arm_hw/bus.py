"""Opening the CAN bus (python-can) for the bridge and the simulated drives.

``interface``: ``socketcan`` on the rig (channel e.g. ``can0``; the bitrate is
set on the link, ``ip link set can0 type can bitrate 1000000``), ``virtual``
inside one process (tests), ``udp_multicast`` between processes on one
machine (channel = a multicast group, ``port`` its UDP port; needs msgpack).
"""

import can
import canopen

INTERFACES = ('socketcan', 'virtual', 'udp_multicast', 'pcan', 'kvaser', 'slcan')


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, port: int = 0,
             **kwargs) -> can.BusABC:
    """A python-can bus for these settings (port: udp_multicast only, 0 = default)."""
    options = dict(interface=interface, channel=channel, **kwargs)
    if interface == 'udp_multicast':
        if port:
            options['port'] = port
    elif interface not in ('virtual', 'socketcan'):
        options['bitrate'] = bitrate
    return can.Bus(**options)


class GatedNetwork(canopen.Network):
    """A canopen Network that can go silent (simulated cable cut: nothing in or out)
    and whose notifier wakes up often enough to stop quickly."""

    NOTIFIER_CYCLE = 0.05
    NOTIFIER_SHUTDOWN_TIMEOUT = 2.0

    def __init__(self, bus=None):
        super().__init__(bus)
        self.silent = False

    def send_message(self, can_id, data, remote=False):
        if not self.silent:
            super().send_message(can_id, data, remote)

    def notify(self, can_id, data, timestamp):
        if not self.silent:
            super().notify(can_id, data, timestamp)
