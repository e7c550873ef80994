"""The bridge's I/O around a BridgeCore: the drives' setup over SDO and the SYNC cycle.

``BridgeBus`` opens the bus (vsa_arm_hw.bus), sets the drives up at configure
(NMT, checks, PDO mapping, zeroing, limits), and runs one bus thread that hands
every received frame to the core and, once started, runs the SYNC cycle;
``CycleStats`` counts cycles and SYNC -> replies latencies for the diagnostics.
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

from vsa_arm_control.rates import INPUT_LATE_S
from .bus import GatedNetwork, open_bus


class ConfigureError(RuntimeError):
    """A drive could not be set up; the message names it and what failed."""


class BridgeBus:
    """The bridge's I/O around a BridgeCore: the drives' setup over SDO and the SYNC cycle.

    One bus thread, from ``connect`` to ``shutdown``: every received frame ->
    ``on_frame`` and, once ``start_cycle``, the cycle at ``rate``
    (``before_cycle()``, ``begin_cycle``, sending). Before each cycle it reads
    every frame already received, so replies are judged only once read: a host
    that holds the thread up delays the SYNCs (late cycles and a warning; the
    drives' heartbeat consumers judge that silence), but replies waiting unread
    in the receive queue never count as missed (with a receive thread of its
    own, scheduled apart from the cycle, they would). It holds ``lock`` around
    the core; ``on_measurement(m)`` and ``on_event(level, text)`` are called
    from it, outside the lock.
    """

    SDO_TIMEOUT = 1.0
    IDLE_WAIT_S = 0.01          # the bus thread's longest wait for a frame before the cycle
    STALL_REPORT_S = INPUT_LATE_S    # a cycle this late is named in a warning ...
    STALL_REPORT_EVERY_S = 1.0       # ... at most once a second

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
        self._cycling = threading.Event()
        self.stats = CycleStats()
        self._error_code_read = set()
        self._stalls = []               # cycle delays [s] not yet reported
        self._stall_reported_at = -math.inf

    # --- connect / configure ----------------------------------------------------------

    def connect(self):
        from .od import drive_object_dictionary
        v, c = self.config.values, self.config
        bus = open_bus(v['bus.interface'], v['bus.channel'], v['bus.bitrate'], v['bus.port'])
        self.network = GatedNetwork(bus, notifier=False)    # read by the bus thread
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
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='bridge_bus', daemon=True)
        self._thread.start()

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
        self._cycling.set()

    def stop_cycle(self):
        """No more SYNCs after the cycle under way (the bus thread goes on reading)."""
        self._cycling.clear()

    def _stop_thread(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self):
        """The bus thread (see the class docstring)."""
        period = self.config.period
        next_t = last = None
        while not self._stop.is_set():
            if not self._cycling.is_set():
                self._receive(self.IDLE_WAIT_S)
                next_t = None
                continue
            now = time.monotonic()
            if next_t is None:
                next_t = last = now
            if now < next_t:
                self._receive(min(next_t - now, self.IDLE_WAIT_S))
                continue
            self._receive(0.0)                 # what has come is read before it is judged
            now = time.monotonic()
            if now - next_t > 0.5 * period:    # late: start again from now, never two
                self.stats.late += 1           # SYNCs closer than half a period (the
                self._note_stall(now - next_t, now)   # drives interpolate over the
                next_t = now                   # interval)
            if now - last < 0.5 * period:
                next_t = last + 0.5 * period
                continue
            last = now
            self._cycle(now)
            next_t += period

    def _receive(self, timeout):
        self.network.dispatch(self.network.receive(timeout))

    def _cycle(self, now):
        self.before_cycle()                    # takes the commands waiting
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

    def _note_stall(self, late, now):
        """A cycle ``late`` [s] behind its time: named in a warning (throttled), not a trip."""
        if late < self.STALL_REPORT_S:
            return
        self._stalls.append(late)
        if now - self._stall_reported_at >= self.STALL_REPORT_EVERY_S:
            self._stall_reported_at = now
            n, worst = len(self._stalls), max(self._stalls)
            self._stalls = []
            self.on_event('warn', f'SYNC cycle {worst:.3f} s late: the bus thread was held up '
                          '(busy host?)' + (f', {n} such delays since the last report'
                                            if n > 1 else ''))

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
        if self._cycling.is_set():
            halted = self.disable(timeout)
            self.stop_cycle()
        self._stop_thread()
        if self.network is not None:
            self.network.disconnect()
            self.network = None
        return halted


class CycleStats:
    """Cycle counts and SYNC -> all replies latencies (last 10 000) of the bridge."""

    def __init__(self):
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
