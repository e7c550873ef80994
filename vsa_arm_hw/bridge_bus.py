"""The bridge's I/O around a BridgeCore: the drives' setup over SDO and the SYNC cycle.

``BridgeBus`` opens the bus (vsa_arm_hw.bus), sets the drives up at configure
(NMT, checks, PDO mapping, zeroing, limits), runs the cycle thread at the
SYNC rate and a reception thread that hands every received frame to the core;
``CycleStats`` counts cycles and SYNC -> replies latencies for the diagnostics,
``HoldUps`` names the threads' delays.
"""

import collections
import math
import sys
import threading
import time
import traceback

import can
from can.interfaces.virtual import VirtualBus
import canopen

from .bus import GatedNetwork, open_bus, waiting_frames
from .diagnostics import HoldUps


def open_failure(interface, channel, bitrate, exc) -> str:
    """Why the bus did not open, and what to check (a configure can be retried)."""
    text = f'cannot open the CAN bus ({interface} {channel}): {exc}'
    if interface == 'socketcan':
        text += (f'; is {channel} there and up (ip link set {channel} up type can bitrate '
                 f'{bitrate})?')
    return text + ('' if text.endswith('?') else '.') + \
        ' Retry: vsa_arm lifecycle hardware_bridge configure'


class ConfigureError(RuntimeError):
    """A drive could not be set up; the message names it and what failed."""


class BridgeBus:
    """The bridge's I/O around a BridgeCore: the drives' setup over SDO and the SYNC cycle.

    Threads: the cycle thread (``before_cycle()``, ``begin_cycle`` and sending,
    at ``rate``; light, so a busy host still runs it on time) and the reception
    thread, from ``connect`` (every received frame -> ``on_frame``). A cycle's
    replies are judged only when the reception thread has read everything
    received: while it is behind (frames waiting in the receive queue, or a
    batch in hand) the cycle is not judged, since the replies may be among them,
    and the delay is named in a warning; behind for the cycles of
    ``heartbeat.consumer_time`` (the deadline the drives hold the bridge to;
    counted in cycles sent, so a stall of the whole process adds none) it
    trips. Both threads hold ``lock`` around the core; ``on_measurement(m)``
    and ``on_event(level, text)`` are called from them, outside the lock.
    """

    SDO_TIMEOUT = 1.0
    RECEIVE_WAIT_S = 0.05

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
        self._thread = self._reader = None
        self._stop = threading.Event()
        self.stats = CycleStats()
        self.hold_ups = HoldUps(self.on_event)
        self._error_code_read = set()
        self._rx_busy = False           # the reception thread has frames in hand
        self._pending = lambda: False   # frames waiting in the receive queue?
        self._behind = 0                # cycles in a row not judged (the reception behind)

    # --- connect / configure ----------------------------------------------------------

    def connect(self):
        from .od import drive_object_dictionary
        v, c = self.config.values, self.config
        try:
            bus = open_bus(v['bus.interface'], v['bus.channel'], v['bus.bitrate'],
                           v['bus.port'])
        except (OSError, can.CanError, ValueError) as exc:
            raise ConfigureError(open_failure(v['bus.interface'], v['bus.channel'],
                                              v['bus.bitrate'], exc)) from None
        self.network = GatedNetwork(bus, notifier=False)    # read by our reception thread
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
        self._pending = waiting_frames(bus)
        self._stop.clear()
        self._reader = threading.Thread(target=self._read, name='bridge_rx', daemon=True)
        self._reader.start()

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
        self._behind_limit = math.ceil(self.config.values['heartbeat.consumer_time'] /
                                       self.config.period)
        self._thread = threading.Thread(target=self._cycle_loop, name='bridge_cycle',
                                        daemon=True)
        self._thread.start()

    def stop_cycle(self):
        """Stop both threads (the cycle's and the reception's)."""
        self._stop.set()
        for attr in ('_thread', '_reader'):
            if getattr(self, attr) is not None:
                getattr(self, attr).join(2.0)
                setattr(self, attr, None)

    def _read(self):
        """The reception thread: every frame to the subscribers (on_frame, SDO), in order."""
        while not self._stop.is_set():
            first = self.network.receive(self.RECEIVE_WAIT_S, limit=1)
            if first:
                self._rx_busy = True
                self.network.dispatch(first + self.network.receive(0.0))
                self._rx_busy = False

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
                self.hold_ups.note(HoldUps.LATE_CYCLE, now - next_t, now)
                next_t = now                   # drives interpolate over the interval)
            if now - last < 0.5 * period:
                next_t = last + 0.5 * period
                continue
            last = now
            self.before_cycle()                # takes the commands waiting (cycle thread)
            behind = self._rx_busy or self._pending()
            caught_up = self._behind if self._behind and not behind else 0
            self._behind = self._behind + 1 if behind else 0
            with self.lock:
                if self._behind >= self._behind_limit and not self.core.trip:
                    self.core.halt(f'reception behind the bus for {self._behind} cycles '
                                   '(frames waiting unread)')
                frames = self.core.begin_cycle(now, time.time_ns(), judge=not behind)
                events, self.core.events = self.core.events, []
            if caught_up:
                self.hold_ups.note(HoldUps.RECEPTION_BEHIND, caught_up * period, now)
            self.stats.cycle(now)
            for cob_id, data in frames:
                try:
                    self.network.send_message(cob_id, data)
                except can.CanError as exc:
                    self.stats.send_errors += 1
                    if self.stats.send_errors in (1, 100, 10000):
                        events.append(('error', f'CAN send failed ({exc})'))
            self.hold_ups.flush(now)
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
    """Cycle counts and SYNC -> all replies latencies (last 10 000) of the bridge.

    The counts run since the start; ``new_window()`` (each periodic report)
    starts the window over which the report judges the rate and the late
    cycles, so one late cycle warns in one report, not in every later one.
    """

    def __init__(self):
        self.cycles = 0
        self.complete = 0
        self.late = 0
        self.send_errors = 0
        self.latencies = collections.deque(maxlen=10000)
        self.started = None
        self.last = None
        self._window = (0, 0, None)      # cycles, late, last cycle's time at its start

    def new_window(self):
        self._window = (self.cycles, self.late, self.last)

    @property
    def window_late(self) -> int:
        """Late cycles in this window."""
        return self.late - self._window[1]

    @property
    def window_s(self) -> float:
        """The window's length so far [s] (from its first cycle to the last)."""
        start = self._window[2] if self._window[2] is not None else self.started
        return (self.last or 0.0) - (start or 0.0)

    @property
    def window_rate(self) -> float:
        """Cycles per second in this window [Hz] (since the start in the first one)."""
        cycles0, _, start = self._window
        if start is None:
            return self.rate
        span = self.window_s
        return (self.cycles - cycles0) / span if span > 0 else 0.0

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
