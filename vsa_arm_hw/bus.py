"""Opening the CAN bus (python-can) for the bridge and the simulated drives.

``interface``: ``socketcan`` on the rig (channel e.g. ``can0``; the bitrate is
set on the link, ``ip link set can0 type can bitrate 1000000``), ``virtual``
inside one process (tests), ``udp_multicast`` between processes on one
machine (channel = a multicast group, ``port`` its UDP port; needs msgpack).
"""

import struct
import sys
import threading
import time
import traceback

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from can.interfaces.virtual import VirtualBus
import canopen

INTERFACES = ('socketcan', 'virtual', 'udp_multicast', 'pcan', 'kvaser', 'slcan')


class CopyingVirtualBus(VirtualBus):
    """python-can's virtual bus, copying a sent frame per receiver with a new Message
    instead of copy.deepcopy (~6 us instead of ~50 us here: at four drives and
    500 Hz that is 0.2 core less). Shares the channels of VirtualBus."""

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
        result = self._multicast.recv(timeout)
        if not result:
            return None, False
        data, sender, timestamp = result
        if sender[1] == self._tx_port:
            return None, False          # our own: BusABC.recv goes on with the time left
        try:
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
    """

    NOTIFIER_CYCLE = 0.05
    NOTIFIER_SHUTDOWN_TIMEOUT = 2.0

    def __init__(self, bus=None, send_timeout=0.001):
        super().__init__(bus)
        self.silent = False
        self.send_timeout = send_timeout
        self.send_dropped = 0           # frames not sent within send_timeout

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


# --- the bridge's runner -------------------------------------------------------------

class ConfigureError(RuntimeError):
    """A drive could not be set up; the message names it and what failed."""


class BridgeBus:
    """The bridge's I/O around a BridgeCore: the drives' setup over SDO and the SYNC cycle.

    Threads: the cycle thread (``before_cycle()``, ``begin_cycle`` and sending,
    at ``rate``) and python-can's notifier (every received frame ->
    ``on_frame``); both hold ``lock`` around the core. ``on_measurement(m)``
    and ``on_event(level, text)`` are called from them, outside the lock.
    """

    SDO_TIMEOUT = 1.0

    def __init__(self, config, on_measurement=None, on_event=None, before_cycle=None):
        from .bridge_core import BridgeCore
        self.config = config
        self.core = BridgeCore(config)
        self.lock = threading.Lock()
        self.on_measurement = on_measurement or (lambda m: None)
        self.on_event = on_event or (lambda level, text: None)
        self.before_cycle = before_cycle or (lambda: None)
        self.network = None
        self.nodes = []
        self._thread = None
        self._stop = threading.Event()
        self.stats = CycleStats()
        self._error_code_read = set()

    # --- connect / configure ----------------------------------------------------------

    def connect(self):
        from .od import drive_object_dictionary
        v, c = self.config.values, self.config
        bus = open_bus(v['bus.interface'], v['bus.channel'], v['bus.bitrate'], v['bus.port'])
        self.network = GatedNetwork(bus)
        self._sender_stamps = isinstance(bus, VirtualBus)
        tension = None if c.tension_object is None else \
            (c.tension_object.index, c.tension_object.subindex)
        rated = round(v['torque.rated'] * 1000)
        for node_id in c.node_ids:
            node = canopen.RemoteNode(node_id, drive_object_dictionary(node_id, tension, rated))
            node.sdo.RESPONSE_TIMEOUT = self.SDO_TIMEOUT
            self.network.add_node(node)
            self.nodes.append(node)
        for cob_id in self.core._by_cob:
            self.network.subscribe(cob_id, self._on_frame)
        self.network.connect()

    def configure(self, boot_timeout=2.0):
        """NMT reset, checks, PDO mapping, zeroing, limits, NMT start, first cycle.
        Raises ConfigureError naming the drive and the step."""
        from . import pdo as pdom
        c, core = self.config, self.core
        with self.lock:
            core.configuring, core.booted = True, set()
        for node in self.nodes:
            node.nmt.send_command(0x82)                   # reset communication
        end = time.monotonic() + boot_timeout
        while time.monotonic() < end and len(core.booted) < len(self.nodes):
            time.sleep(0.005)
        missing = [d.motor for d in core.drives if d.motor not in core.booted]
        if missing:
            raise ConfigureError(f'no boot-up from {missing} within {boot_timeout} s after '
                                 'NMT reset communication (powered? node ids? bus?)')
        counts, joint_counts, tensions = [], [], []
        for i, (node, drive) in enumerate(zip(self.nodes, core.drives)):
            step = 'checks'
            try:
                self._check_drive(node)
                step = 'PDO mapping'
                for layout in core.layouts[i].all:
                    self._map_pdo(node, layout)
                used = {(p.kind, p.number) for p in core.layouts[i].all}
                for kind in (pdom.RX, pdom.TX):
                    for number in (1, 2, 3, 4):
                        if (kind, number) not in used:
                            self._map_pdo(node, pdom.PdoLayout(kind, number, ()), enabled=False)
                step = 'zeroing'
                counts.append(node.sdo[0x6064].raw)
                joint_counts.append(node.sdo[0x60E4][1].raw if c.joint_axes[i] else 0)
                if c.tension_object is not None:
                    t = c.tension_object
                    obj = node.sdo[t.index] if not t.subindex else node.sdo[t.index][t.subindex]
                    tensions.append(obj.raw)
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                raise ConfigureError(f'{drive.motor} (node {node.id}): {step}: {exc}') from None
        with self.lock:
            try:
                thetas = core.zero(counts, joint_counts, tensions)
            except ValueError as exc:
                raise ConfigureError(str(exc)) from None
        self.on_event('info', 'zeroed: theta = ' + ', '.join(
            f'{d.motor} {t:+.4f}' for d, t in zip(core.drives, thetas)) + ' rad')
        for i, (node, drive) in enumerate(zip(self.nodes, core.drives)):
            for index, subindex, value in core.drive_settings(i):
                try:
                    obj = node.sdo[index] if index not in (0x607D, 0x1016) else \
                        node.sdo[index][subindex]
                    obj.raw = value
                    if obj.raw != value:
                        raise ConfigureError(f'{drive.motor}: {index:#06x}:{subindex} reads '
                                             f'back {obj.raw}, wrote {value}')
                except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                    raise ConfigureError(f'{drive.motor} (node {node.id}): writing '
                                         f'{index:#06x}:{subindex} = {value}: {exc}') from None
        with self.lock:
            core.configuring = False
        for node in self.nodes:
            node.nmt.send_command(0x01)                   # start: PDOs flow
        self.start_cycle()
        if not self.wait(lambda: core.cycle > 3 and core.missed == 0 and
                         all(d.state is not None for d in core.drives), 1.0):
            raise ConfigureError('the drives do not answer the SYNC cycle: ' + ', '.join(
                f'{d.motor}: {d.state.value if d.state else "no reply"}' for d in core.drives))

    def _check_drive(self, node):
        from . import cia402 as ds
        device = node.sdo[ds.DEVICE_TYPE].raw
        if device & 0xFFFF != ds.PROFILE_402:
            raise ConfigureError(f'node {node.id}: device type {device:#010x} is not a CiA 402 '
                                 'drive')
        modes = node.sdo[ds.SUPPORTED_DRIVE_MODES].raw
        need = ds.SUPPORTED_MODES_BITS[ds.MODE_CSP] | ds.SUPPORTED_MODES_BITS[ds.MODE_CST]
        if modes & need != need:
            raise ConfigureError(f'node {node.id}: supported modes {modes:#x} lack CSP or CST')
        if self.config.values['torque.check_rated']:
            rated = node.sdo[ds.MOTOR_RATED_TORQUE].raw * 1e-3
            want = self.config.values['torque.rated']
            if abs(rated - want) > 0.01 * want:
                raise ConfigureError(f'node {node.id}: motor rated torque (0x6076) is '
                                     f'{rated} N m, the config says {want} N m')

    def _map_pdo(self, node, layout, enabled=True):
        from . import pdo as pdom
        maps = (node.rpdo if layout.kind == pdom.RX else node.tpdo)[layout.number]
        maps.clear()
        for e in layout.entries:
            maps.add_variable(e.index, e.subindex)
        maps.cob_id = layout.cob_id(node.id)
        maps.trans_type = layout.transmission_type
        maps.enabled = enabled
        maps.save()
        if enabled:   # canopen subscribed its own decoder; the core decodes with one Struct
            self.network.unsubscribe(maps.cob_id, maps.on_message)

    # --- the cycle ----------------------------------------------------------------------

    def start_cycle(self):
        if sys.getswitchinterval() > 0.001:   # a GIL hand-over within the cycle's slack
            sys.setswitchinterval(0.0005)
        self._stop.clear()
        self._thread = threading.Thread(target=self._cycle_loop, name='bridge_cycle',
                                         daemon=True)
        self._thread.start()

    def stop_cycle(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _cycle_loop(self):
        period = self.config.period
        next_t = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)
                continue
            if now - next_t > 0.5 * period:    # late: start again from now, never two
                self.stats.late += 1           # SYNCs closer than half a period (the
                next_t = now                   # drives interpolate over the interval)
            if now - last < 0.5 * period:
                next_t = last + 0.5 * period
                continue
            last = now
            self.before_cycle()                # takes the commands waiting (cycle thread)
            with self.lock:
                frames = self.core.begin_cycle(now, time.time_ns())
                events, self.core.events = self.core.events, []
            self.stats.cycle(now)
            for cob_id, data in frames:
                try:
                    self.network.send_message(cob_id, data)
                except can.CanError as exc:
                    self.stats.send_errors += 1
                    if self.stats.send_errors in (1, 100, 10000):
                        events.append(('error', f'CAN send failed ({exc})'))
            self._report(events)
            next_t += period

    def _report(self, events, measurement=None):
        """Hand events and a measurement to the owner; its errors never stop the cycle."""
        try:
            if measurement is not None:
                self.on_measurement(measurement)
            for level, text in events:
                self.on_event(level, text)
        except Exception:  # noqa: BLE001 - a publishing problem must not stop the drives' cycle
            traceback.print_exc()

    def _on_frame(self, cob_id, data, timestamp):
        now = time.monotonic()
        with self.lock:
            measurement = self.core.on_frame(cob_id, data, now, self._sent_at(timestamp))
            events, self.core.events = self.core.events, []
            if measurement is not None:
                self.stats.replied(now - self.core.sync_at)
            faulted = [i for i, d in enumerate(self.core.drives)
                       if d.state is not None and d.state.name.startswith('FAULT')]
        self._report(events, measurement)
        for i in faulted:
            if i not in self._error_code_read:
                self._error_code_read.add(i)
                threading.Thread(target=self._read_error_code, args=(i,), daemon=True).start()

    def _sent_at(self, timestamp):
        """The sender's time of a frame where the interface stamps it (virtual), else None
        (udp_multicast and socketcan stamp the reception)."""
        return timestamp if self._sender_stamps else None

    def _read_error_code(self, i):
        try:
            code = self.nodes[i].sdo[0x603F].raw
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
            self.on_event('warn', f'{self.core.drives[i].motor}: 0x603F not readable: {exc}')
            return
        from .cia402 import emcy_text
        with self.lock:
            self.core.drives[i].error_code = code
        self.on_event('error', f'{self.core.drives[i].motor}: error code (0x603F) {code:#06x} '
                      f'{emcy_text(code)}')

    # --- requests ------------------------------------------------------------------------

    def wait(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if predicate():
                    return True
            time.sleep(0.002)
        with self.lock:
            return bool(predicate())

    def enable(self, timeout):
        """Enable every drive (actual position copied to the target); a reason on failure."""
        with self.lock:
            reason = self.core.enable()
        if reason:
            return reason
        if self.wait(lambda: self.core.all_enabled or self.core.trip, timeout) and \
                not self.core.trip:
            return None
        with self.lock:
            self.core.disable()
            states = ', '.join(f'{d.motor}: {d.state.value if d.state else "no reply"}'
                               for d in self.core.drives)
            return self.core.trip or f'drives not enabled within {timeout} s ({states})'

    def disable(self, timeout=0.5):
        """Quick stop (no trip); True once every drive reports halted."""
        with self.lock:
            self.core.disable()
        return self.wait(lambda: self.core.all_halted, timeout)

    def halt(self, reason, timeout=0.5):
        with self.lock:
            self.core.halt(reason)
        return self.wait(lambda: self.core.all_halted, timeout)

    def recover(self, timeout):
        """Fault reset where needed, then enable if the bridge is enabled; a reason on failure."""
        with self.lock:
            self.core.recover()
            self._error_code_read.clear()
        done = self.wait(lambda: not self.core.resetting and (
            not self.core.enabled or self.core.all_enabled or self.core.trip), timeout)
        with self.lock:
            if done and not self.core.trip:
                return None
            if self.core.resetting:
                self.core.resetting = False
                still = [d.motor for d in self.core.drives if d.state and
                         d.state.name.startswith('FAULT')]
                self.core.halt(f'fault reset failed: {still} still in fault')
            return self.core.trip or 'recover timed out'

    def shutdown(self, timeout=0.5):
        """Quick stop, wait for the drives to report it (bounded), stop, disconnect."""
        halted = True
        if self._thread is not None:
            halted = self.disable(timeout)
            self.stop_cycle()
        if self.network is not None:
            self.network.disconnect()
            self.network = None
        return halted


class CycleStats:
    """Cycle counts and SYNC -> all replies latencies (last 10 000) of the bridge."""

    def __init__(self):
        import collections
        self.cycles = 0
        self.complete = 0
        self.late = 0
        self.send_errors = 0
        self.latencies = collections.deque(maxlen=10000)
        self.started = None
        self.last = None

    def cycle(self, now):
        self.cycles += 1
        self.started = self.started or now
        self.last = now

    def replied(self, latency):
        self.complete += 1
        self.latencies.append(latency)

    @property
    def rate(self):
        if not self.started or self.last == self.started:
            return 0.0
        return (self.cycles - 1) / (self.last - self.started)
