"""Opening the CAN bus (python-can) for the bridge and the simulated drives.

``interface``: ``socketcan`` on the rig (channel e.g. ``can0``; the bitrate is
set on the link, ``ip link set can0 type can bitrate 1000000``), ``virtual``
inside one process (tests), ``udp_multicast`` between processes on one
machine (channel = a multicast group, ``port`` its UDP port; needs msgpack).
"""

import select
import struct
import time

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from can.interfaces.virtual import VirtualBus
import canopen

INTERFACES = ('socketcan', 'virtual', 'udp_multicast', 'pcan', 'kvaser', 'slcan')


class CopyingVirtualBus(VirtualBus):
    """python-can's virtual bus, copying a sent frame per receiver with a new Message
    instead of copy.deepcopy (far cheaper, and the bus carries a frame per drive
    every cycle; docs/benchmarks.md). Shares the channels of VirtualBus."""

    def send(self, msg, timeout=None):
        self._check_if_open()
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            bus_queue.put(can.Message(
                timestamp=stamp, arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, dlc=msg.dlc, channel=self.channel_id,
                is_rx=bus_queue is not self.queue, check=False), block=True, timeout=timeout)


class OwnFramesSkippedUdpBus(UdpMulticastBus):
    """python-can's udp_multicast bus, sending from a socket of its own, so that the
    datagrams it sent itself (multicast loop-back gives every process on the group
    each one) are recognised by their source port and skipped before they are
    unpacked into Messages: on a CANopen master or drive about half of what arrives.
    A real CAN controller does not hand its own frames back either."""

    def __init__(self, channel, port=43113, **kwargs):
        super().__init__(channel, port=port, **kwargs)
        import socket
        receiver = self._multicast
        family = socket.AF_INET if receiver.ip_version == 4 else socket.AF_INET6
        self._tx = socket.socket(family, socket.SOCK_DGRAM)
        if receiver.ip_version == 4:
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL,
                                struct.pack('@I', receiver.hop_limit))
        else:
            self._tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS,
                                struct.pack('@I', receiver.hop_limit))
        self._tx.bind(('0.0.0.0', 0) if family == socket.AF_INET else ('::', 0))
        self._tx_port = self._tx.getsockname()[1]
        self._tx_timeout = None
        self._destination = (receiver.group, receiver.port)
        _enlarge_buffers(receiver._socket)
        _enlarge_buffers(self._tx)

    def _recv_internal(self, timeout):
        while True:
            result = self._multicast.recv(timeout)
            if not result:
                return None, False          # BusABC.recv goes on with the time left
            data, sender, timestamp = result
            if sender[1] != self._tx_port:
                break
            timeout = 0.0                   # our own: skipped, and whatever is queued behind
        try:                                # it is looked at now (recv(0) drains past it)
            return unpack_message(data, replace={'timestamp': timestamp}, check=True), False
        except Exception as exc:  # noqa: BLE001 - as python-can reports it
            raise can.CanOperationError('could not unpack received message') from exc

    def send(self, msg, timeout=None):
        if timeout != self._tx_timeout:
            self._tx_timeout = timeout
            self._tx.settimeout(timeout)
        data = pack_message(msg)
        try:
            if self._tx.sendto(data, self._destination) < len(data):
                raise TimeoutError()
        except TimeoutError:
            raise can.CanTimeoutError() from None
        except OSError as exc:
            raise can.CanOperationError('failed to send via socket') from exc

    def shutdown(self):
        super().shutdown()
        self._tx.close()


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, port: int = 0,
             **kwargs) -> can.BusABC:
    """A python-can bus for these settings (port: udp_multicast only, 0 = default)."""
    if interface == 'virtual':
        return CopyingVirtualBus(channel=channel, **kwargs)
    if interface == 'udp_multicast':
        return OwnFramesSkippedUdpBus(channel, **({'port': port} if port else {}), **kwargs)
    options = dict(interface=interface, channel=channel, **kwargs)
    if interface != 'socketcan':
        options['bitrate'] = bitrate
    return can.Bus(**options)


def waiting_frames(bus):
    """A check whether frames wait unread in ``bus``'s receive queue (a socket with a
    file descriptor, the virtual bus's queue; other interfaces: never known)."""
    if isinstance(bus, VirtualBus):
        return lambda: not bus.queue.empty()
    try:
        fd = bus.fileno()
    except NotImplementedError:
        return lambda: False
    return lambda: bool(select.select([fd], [], [], 0)[0])


def _enlarge_buffers(sock, size=8 << 20):
    """8 MB socket buffers for udp_multicast (python-can keeps the kernel's default
    ~200 kB): every process on the group receives every frame, and one not
    scheduled for 50 ms would otherwise fill the buffers and block every sender."""
    import socket
    for force, plain in ((getattr(socket, 'SO_RCVBUFFORCE', None), socket.SO_RCVBUF),
                         (getattr(socket, 'SO_SNDBUFFORCE', None), socket.SO_SNDBUF)):
        for option in (force, plain):
            if option is None:
                continue
            try:
                sock.setsockopt(socket.SOL_SOCKET, option, size)
                break
            except OSError:
                continue


class GatedNetwork(canopen.Network):
    """A canopen Network that never blocks long on a send, can go silent (a simulated
    cable cut: nothing in or out), and whose notifier stops quickly.

    Sends time out after ``send_timeout`` [s] (python-can raises CanTimeoutError):
    a full transmit queue must cost the cycle a frame, not stall it. (On
    udp_multicast a receiver that stops reading fills the sender's socket buffer:
    measured here, blocking sends stalled the bridge's cycle for up to 170 ms.)

    ``notifier=False``: ``connect()`` starts no python-can Notifier thread; the
    owner reads the bus itself in the thread that judges what came (``receive``
    then ``dispatch``), so that a watchdog never counts as missing a frame that
    is waiting, unread, in the receive queue (two threads run when the host
    lets them, not in step).
    """

    NOTIFIER_CYCLE = 0.05
    NOTIFIER_SHUTDOWN_TIMEOUT = 2.0
    RECEIVE_LIMIT = 10000           # frames read at once at most (a flood still yields)

    def __init__(self, bus=None, send_timeout=0.001, notifier=True):
        super().__init__(bus)
        self.silent = False
        self.send_timeout = send_timeout
        self.send_dropped = 0           # frames not sent within send_timeout
        self.notifier_thread = notifier
        self.receive_errors = 0         # frames the interface could not read or unpack

    def connect(self, *args, **kwargs):
        if self.notifier_thread:
            return super().connect(*args, **kwargs)
        if self.bus is None:
            raise RuntimeError('GatedNetwork(notifier=False) needs an open bus')
        return self

    def receive(self, timeout, limit=RECEIVE_LIMIT):
        """Every frame the bus holds now (at most ``limit``), waiting up to ``timeout``
        [s] for the first (python-can Messages, in order; [] if none came)."""
        frames = []
        while len(frames) < limit:
            try:
                msg = self.bus.recv(timeout if not frames else 0.0)
            except can.CanOperationError:
                self.receive_errors += 1
                break
            if msg is None:
                break
            frames.append(msg)
        return frames

    def dispatch(self, frames):
        """Hand frames to the subscribers, as the Notifier would (each listener,
        which for canopen skips error and remote frames and logs a callback's error)."""
        for msg in frames:
            for listener in self.listeners:
                listener(msg)

    def send_message(self, can_id, data, remote=False):
        if self.silent:
            return
        if not self.bus:
            raise RuntimeError('Not connected to CAN bus')
        msg = can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id, data=data,
                          is_remote_frame=remote)
        with self.send_lock:
            try:
                self.bus.send(msg, timeout=self.send_timeout)
            except can.CanTimeoutError:
                self.send_dropped += 1      # a full transmit queue: this frame is lost

    def notify(self, can_id, data, timestamp):
        if not self.silent:
            super().notify(can_id, data, timestamp)
