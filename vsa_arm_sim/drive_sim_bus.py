"""One simulated drive on the CAN bus: canopen's LocalNode for SDO, our NMT, PDOs and EMCY.

canopen's LocalNode answers SDO from the object dictionary of vsa_arm_hw.od;
its write and read callbacks connect the dictionary to the DriveModel
(vsa_arm_sim.cia402_drive) and check what a real drive checks:

* SDO writes: PDO mapping only while the PDO is disabled, only mappable
  objects of the right size and direction, at most 64 bits (aborts 0x06040041,
  0x06040042, 0x08000022); modes other than 8 and 10, option codes out of
  range (0x06090030); wrong data length (0x06070010, by LocalNode itself);
* RPDOs: only in NMT operational, only on an enabled and mapped COB-ID, only
  with the mapped length (else EMCY 0x8210 / 0x8220, frame dropped);
* SYNC: 0 or 1 data bytes (else EMCY 0x8240).

NMT is handled here, not by canopen's NmtSlave (whose heartbeat runs in its
own python-can thread, which a bus-silence fault could not stop): start,
stop, pre-operational, reset with a boot-up message. Every refused input is
kept in ``rejected`` as (kind, detail), for tests.
"""

import canopen

from vsa_arm_hw import cia402 as ds
from vsa_arm_hw import pdo as pdom
from vsa_arm_hw.od import drive_object_dictionary, mappable

NMT_OPERATIONAL, NMT_STOPPED, NMT_PRE_OPERATIONAL, NMT_INITIALISING = 5, 4, 127, 0
_NMT = {1: NMT_OPERATIONAL, 2: NMT_STOPPED, 128: NMT_PRE_OPERATIONAL}
EMCY_SYNC_LENGTH = 0x8240
PDO_INVALID = 1 << 31
# Process data the model understands, by (index, subindex).
RX_NAMES = {(ds.CONTROLWORD, 0): 'controlword', (ds.TARGET_POSITION, 0): 'target_position',
            (ds.TARGET_TORQUE, 0): 'target_torque', (ds.MODES_OF_OPERATION, 0): 'mode'}


class _Pdo:
    """The communication and mapping parameters of one PDO, as written by SDO."""

    def __init__(self, kind, number, node_id):
        self.layout_kind, self.number = kind, number
        self.cob_id = pdom.PdoLayout(kind, number, ()).cob_id(node_id) | PDO_INVALID
        self.transmission_type = 255
        self.count = 0
        self.entries = [0] * 9             # sub 1..8 mapping words
        self.layout = None                 # the active PdoLayout while valid
        self.sync_count = 0

    @property
    def valid(self):
        return not self.cob_id & PDO_INVALID


class SimulatedDrive:
    """A DriveModel behind a LocalNode on a canopen Network."""

    def __init__(self, model, network, tension_object=None, rated_torque_mnm=90, clock=None,
                 wall_clock=None):
        self.model = model
        self.node_id = node_id = model.node_id
        self.network = network
        self.clock = clock                 # the model's time (the plant's)
        self.wall_clock = wall_clock or clock   # heartbeats are timed in wall time
        self.od = drive_object_dictionary(node_id, tension_object, rated_torque_mnm)
        self.tension_object = tension_object
        self.node = canopen.LocalNode(node_id, self.od)
        for rec in (0x1400, 0x1401, 0x1402, 0x1403, 0x1800, 0x1801, 0x1802, 0x1803):
            self.od[rec][1].default |= PDO_INVALID
        network.add_node(self.node)
        network.unsubscribe(0, self.node.nmt.on_command)          # NMT is ours (see above)
        self.node._write_callbacks.remove(self.node.nmt.on_write)  # no NmtSlave heartbeat thread
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self.nmt_state = NMT_INITIALISING
        self.heartbeat_ms = 0
        self.pdos = {(k, n): _Pdo(k, n, node_id) for k in (pdom.RX, pdom.TX) for n in (1, 2, 3, 4)}
        self._rx_by_cob = {}
        self._tx_sync = []
        self.inputs = {}                   # (index, sub) -> value of wired signals (tension, ...)
        self.rejected = []
        for n in (1, 2, 3, 4):
            network.subscribe(pdom.PdoLayout(pdom.RX, n, ()).cob_id(node_id), self.on_rpdo)

    # --- NMT -------------------------------------------------------------------

    def boot(self):
        """Power-on: boot-up message, then pre-operational."""
        self.nmt_state = NMT_INITIALISING
        self.network.send_message(0x700 + self.node_id, [0])
        self.nmt_state = NMT_PRE_OPERATIONAL

    def on_nmt(self, command, node_id):
        if node_id not in (0, self.node_id):
            return
        if command in _NMT:
            self.nmt_state = _NMT[command]
        elif command in (129, 130):
            self.boot()

    def heartbeat_frame(self):
        return 0x700 + self.node_id, bytes([self.nmt_state])

    # --- SDO callbacks (LocalNode) -----------------------------------------------

    def _reject(self, kind, detail, emcy=None, abort=None):
        self.rejected.append((kind, detail))
        if emcy is not None:
            self.node.emcy.send(emcy, 0x00, bytes(5))
        if abort is not None:
            raise canopen.SdoAbortedError(abort)

    def _now(self):
        return self.clock() if self.clock else 0.0

    def _on_read(self, index, subindex, od):
        m = self.model
        if index == ds.STATUSWORD:
            return m.statusword()
        if index == ds.POSITION_ACTUAL:
            return self.inputs.get((index, 0), 0)
        if index == ds.TORQUE_ACTUAL:
            return m.torque_permille()
        if index == ds.MODES_OF_OPERATION_DISPLAY:
            return m.mode
        if index == ds.ERROR_CODE:
            return m.error_code
        if index == ds.ERROR_REGISTER:
            return 1 if ds.is_faulted(m.state) else 0
        if (index, subindex) in self.inputs:
            return self.inputs[(index, subindex)]
        return None

    def _on_write(self, index, subindex, od, data):
        value = od.decode_raw(data)
        m = self.model
        if 0x1400 <= index <= 0x1403 or 0x1800 <= index <= 0x1803:
            self._write_pdo_comm(self.pdos[(pdom.RX if index < 0x1800 else pdom.TX,
                                            (index & 0xF) + 1)], subindex, value)
        elif 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03:
            self._write_pdo_map(self.pdos[(pdom.RX if index < 0x1A00 else pdom.TX,
                                           (index & 0xF) + 1)], subindex, value)
        elif index == ds.MODES_OF_OPERATION:
            if value not in (ds.MODE_CSP, ds.MODE_CST):
                self._reject('sdo', f'mode {value} not supported', abort=ds.SDO_ABORT_VALUE_RANGE)
            m.set_mode(value, self._now())
        elif index == ds.CONTROLWORD:
            m.apply('controlword', value, self._now())
        elif index == ds.ABORT_CONNECTION_OPTION:
            self._in_range('0x6007', value, 0, 3)
            m.abort_option = value
        elif index == ds.QUICK_STOP_OPTION:
            self._in_range('0x605A', value, 0, 8)
            m.quick_stop_option = value
        elif index == ds.FAULT_REACTION_OPTION:
            self._in_range('0x605E', value, 0, 2)
            m.fault_reaction = value
        elif index == ds.MAX_TORQUE:
            m.max_torque = value
        elif index == ds.SOFTWARE_POSITION_LIMIT:
            if subindex == 1:
                m.limit_min = value
            else:
                m.limit_max = value
        elif index == ds.FOLLOWING_ERROR_WINDOW:
            m.following_window = value
        elif index == ds.FOLLOWING_ERROR_TIMEOUT:
            m.following_timeout = value
        elif index == ds.QUICK_STOP_DECELERATION:
            m.quick_stop_deceleration = value
        elif index == ds.HEARTBEAT_CONSUMER:
            m.consumer_node, m.consumer_time_ms = (value >> 16) & 0x7F, value & 0xFFFF
            self.network.subscribe(0x700 + m.consumer_node, self.on_host_heartbeat)
        elif index == ds.HEARTBEAT_PRODUCER:
            self.heartbeat_ms = value
        elif index == ds.COMM_CYCLE_PERIOD:
            m.cycle_period = value * 1e-6

    def _in_range(self, name, value, low, high):
        if not low <= value <= high:
            self._reject('sdo', f'{name} = {value} outside [{low}, {high}]',
                         abort=ds.SDO_ABORT_VALUE_RANGE)

    def _write_pdo_comm(self, p, subindex, value):
        if subindex == 1:
            if p.valid and not value & PDO_INVALID and value & 0x7FF != p.cob_id & 0x7FF:
                self._reject('sdo', f'{p.layout_kind}PDO{p.number}: COB-ID changed while valid',
                             abort=ds.SDO_ABORT_VALUE_RANGE)
            if not value & PDO_INVALID:
                p.layout = self._layout_of(p)
            else:
                p.layout = None
            p.cob_id = value
            p.keys = [(e.index, e.subindex) for e in p.layout.entries] if p.layout else []
            self._rx_by_cob = {q.cob_id & 0x7FF: q for q in self.pdos.values()
                               if q.layout_kind == pdom.RX and q.valid}
            self._tx_sync = [q for q in self.pdos.values() if q.layout_kind == pdom.TX and
                             q.layout is not None and q.transmission_type <= 240]
        elif subindex == 2:
            if not (value <= 240 or value in (254, 255)):
                self._reject('sdo', f'transmission type {value} not supported',
                             abort=ds.SDO_ABORT_VALUE_RANGE)
            p.transmission_type = value
            self._tx_sync = [q for q in self.pdos.values() if q.layout_kind == pdom.TX and
                             q.layout is not None and q.transmission_type <= 240]

    def _entry_of(self, p, word):
        index, subindex, bits = pdom.parse_mapping(word)
        var = mappable(self.od, index, subindex)
        if var is None or len(var) != bits or \
                (p.layout_kind == pdom.RX and not var.writable) or \
                (p.layout_kind == pdom.TX and not var.readable):
            self._reject('sdo', f'{index:#06x}:{subindex} ({bits} bits) cannot be mapped to '
                         f'{p.layout_kind}PDO{p.number}', abort=ds.SDO_ABORT_NOT_MAPPABLE)
        name = RX_NAMES.get((index, subindex)) if p.layout_kind == pdom.RX else None
        if p.layout_kind == pdom.RX and name is None:
            self._reject('sdo', f'{index:#06x} is not process data this drive takes',
                         abort=ds.SDO_ABORT_NOT_MAPPABLE)
        return pdom.Entry(index, subindex, bits, var.data_type in (2, 3, 4),
                          name or f'{index:#06x}:{subindex}')

    def _write_pdo_map(self, p, subindex, value):
        if p.valid:
            self._reject('sdo', f'{p.layout_kind}PDO{p.number} mapped while valid',
                         abort=ds.SDO_ABORT_DEVICE_STATE)
        if subindex == 0:
            if value > 8:
                self._reject('sdo', f'{value} mapped objects', abort=ds.SDO_ABORT_VALUE_RANGE)
            entries = [self._entry_of(p, w) for w in p.entries[1:value + 1]]
            if sum(e.bits for e in entries) > 64:
                self._reject('sdo', f'{p.layout_kind}PDO{p.number} over 64 bits',
                             abort=ds.SDO_ABORT_PDO_TOO_LONG)
            p.count = value
        else:
            if p.count:
                self._reject('sdo', 'mapping entry written while the count is not 0',
                             abort=ds.SDO_ABORT_DEVICE_STATE)
            if value:
                self._entry_of(p, value)
            p.entries[subindex] = value

    def _layout_of(self, p):
        entries = tuple(self._entry_of(p, w) for w in p.entries[1:p.count + 1])
        return pdom.PdoLayout(p.layout_kind, p.number, entries, p.transmission_type) \
            if entries else None

    # --- process data ---------------------------------------------------------------

    def on_rpdo(self, cob_id, data, timestamp):
        if self.nmt_state != NMT_OPERATIONAL:
            return
        p = self._rx_by_cob.get(cob_id)
        if p is None or p.layout is None:
            return self._reject('rpdo', f'{cob_id:#05x}: not an enabled, mapped RPDO',
                                emcy=ds.EMCY_PDO_LENGTH)
        try:
            values = p.layout.unpack(data)
        except ValueError as exc:
            code = ds.EMCY_PDO_LENGTH if len(data) < p.layout.size else \
                ds.EMCY_PDO_LENGTH_EXCEEDED
            return self._reject('rpdo', str(exc), emcy=code)
        now = self._now()
        for entry, value in zip(p.layout.entries, values):
            if p.transmission_type <= 240:
                self.model.latch(entry.name, value)
            else:
                self.model.apply(entry.name, value, now)

    def on_host_heartbeat(self, cob_id, data, timestamp):
        self.model.host_heartbeat(cob_id - 0x700, self.wall_clock())

    def tpdo_frames(self, position_counts):
        """The TPDO frames due at this SYNC (values sampled now)."""
        if self.nmt_state != NMT_OPERATIONAL:
            return []
        m = self.model
        live = {(ds.STATUSWORD, 0): m.statusword, (ds.TORQUE_ACTUAL, 0): m.torque_permille,
                (ds.MODES_OF_OPERATION_DISPLAY, 0): lambda: m.mode,
                (ds.ERROR_CODE, 0): lambda: m.error_code,
                (ds.ERROR_REGISTER, 0): lambda: 1 if ds.is_faulted(m.state) else 0}
        frames = []
        for p in self._tx_sync:
            p.sync_count += 1
            if p.transmission_type > 1 and p.sync_count % p.transmission_type:
                continue
            values = []
            for key in p.keys:
                if key == (ds.POSITION_ACTUAL, 0):
                    values.append(position_counts)
                elif key in live:
                    values.append(live[key]())
                else:
                    values.append(self.inputs.get(key, 0))
            frames.append((p.cob_id & 0x7FF, p.layout.pack(*values)))
        return frames

    def check_sync(self, data) -> bool:
        if len(data) > 1:
            self._reject('sync', f'SYNC with {len(data)} data bytes', emcy=EMCY_SYNC_LENGTH)
            return False
        return True

    def drain_emcy(self):
        """Send the model's pending EMCY messages."""
        while self.model.emcy:
            code, register, data = self.model.emcy.pop(0)
            self.node.emcy.send(code, register, data)
