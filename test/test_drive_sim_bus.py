"""Pins the simulated drives on a python-can virtual bus, against a plain canopen master.

The master here is written with canopen directly (not the bridge), so the drive
simulator is checked as a CiA 402 device: PDO mapping over SDO (canopen's
PdoMap.save) is accepted, a mapping or value a drive cannot take is aborted
with the right SDO abort code; the controlword path enables it and the motor
then holds in CSP (no jump); every malformed frame is refused with an EMCY and
changes nothing: an RPDO of the wrong length, an RPDO on a disabled COB-ID, an
illegal controlword, a SYNC with 2 data bytes; PDOs are ignored before NMT
start; the host heartbeat loss quick-stops it (0x6007 = 3) with EMCY 0x8130; an
injected fault is reported (EMCY, statusword, 0x603F) and cleared by a fault reset.
A drive that fell behind (SYNCs queued while its thread could not run) answers the
newest SYNC of the backlog as soon as it runs again, the older ones superseded.
"""

import struct
import threading
import time
import uuid

import canopen
import pytest

from polling import wait_for
from vsa_arm_hw import cia402 as ds
from vsa_arm_hw import pdo
from vsa_arm_hw.bus import GatedNetwork, open_bus
from vsa_arm_hw.od import drive_object_dictionary
from vsa_arm_sim.drive_sim import DriveSimConfig, DriveSimulator, default_wiring

LAYOUT = pdo.drive_layout(pdo.tension_entry(0x2200))
HOST = 100


class Master:
    """canopen Network + RemoteNode 1 + a log of received frames."""

    def __init__(self, channel):
        self.net = GatedNetwork(open_bus("virtual", channel))
        self.frames = []
        self.net.listeners.append(self)
        self.net.connect()
        self.node = self.net.add_node(1, drive_object_dictionary(1))

    def __call__(self, msg):            # a python-can Notifier listener
        self.frames.append((msg.arbitration_id, bytes(msg.data)))

    def received(self, cob_id):
        return [d for c, d in self.frames if c == cob_id]

    def emcy_codes(self):
        return [struct.unpack_from('<H', d)[0] for d in self.received(0x81)]

    def configure(self):
        for layout, maps in ((LAYOUT.rpdo1, self.node.rpdo[1]), (LAYOUT.rpdo2, self.node.rpdo[2]),
                             (LAYOUT.tpdo1, self.node.tpdo[1]), (LAYOUT.tpdo2, self.node.tpdo[2])):
            maps.clear()
            for e in layout.entries:
                maps.add_variable(e.index, e.subindex)
            maps.cob_id, maps.trans_type, maps.enabled = layout.cob_id(1), 1, True
            maps.save()
        self.node.sdo[ds.MODES_OF_OPERATION].raw = ds.MODE_CSP
        self.node.sdo[ds.QUICK_STOP_OPTION].raw = ds.QUICK_STOP_AND_HOLD

    def cycle(self, controlword, position=None, torque=0, settle=0.003):
        """RPDO1 + SYNC; returns the TPDO1 values of this cycle."""
        n = len(self.received(0x181))
        if position is None:
            position = self.tpdo1()[1] if self.received(0x181) else 0
        self.net.send_message(0x201, LAYOUT.rpdo1.pack(controlword, position, torque))
        self.net.send_message(0x80, b'')
        assert wait_for(lambda: len(self.received(0x181)) > n, 5.0), 'no TPDO1 reply'
        time.sleep(settle)
        return self.tpdo1()

    def tpdo1(self):
        return LAYOUT.tpdo1.unpack(self.received(0x181)[-1])

    def state(self):
        return ds.decode_statusword(self.tpdo1()[0])

    def enable(self):
        for _ in range(20):
            if self.state_after(ds.CONTROLWORD_OF[ds.Command.SHUTDOWN]) is not None and \
                    self.state() is ds.State.OPERATION_ENABLED:
                return
        raise AssertionError(f'not enabled: {self.state()}')

    def state_after(self, _word):
        word = ds.command_towards(self.state(), ds.Goal.ENABLED) if self.received(0x181) \
            else 0x06
        self.cycle(word)
        return self.state()


@pytest.fixture
def rig():
    channel = f'drive_sim_test_{uuid.uuid4().hex}'
    config = DriveSimConfig(wiring=default_wiring(power_on_counts=5000),
                            initial_motor_positions=(0.3, 0.3, 0.3, 0.3))
    sim = DriveSimulator(config, open_bus('virtual', channel)).start()
    master = Master(channel)
    yield sim, master
    master.net.disconnect()
    sim.stop()


def test_sdo_configuration_and_refused_values(rig):
    sim, m = rig
    assert m.node.sdo[ds.DEVICE_TYPE].raw & 0xFFFF == ds.PROFILE_402
    m.configure()
    assert m.node.sdo[0x1A00][1].raw == pdo.STATUSWORD.mapping
    assert m.node.sdo[ds.MODES_OF_OPERATION].raw == ds.MODE_CSP
    with pytest.raises(canopen.SdoAbortedError) as err:
        m.node.sdo[ds.MODES_OF_OPERATION].raw = 7          # not a mode this drive has
    assert err.value.code == ds.SDO_ABORT_VALUE_RANGE
    with pytest.raises(canopen.SdoAbortedError) as err:
        m.node.sdo[0x1A00][1].raw = 0x60640020             # TPDO1 is valid: mapping locked
    assert err.value.code == ds.SDO_ABORT_DEVICE_STATE
    m.node.sdo[0x1802][1].raw = 0x80000381                 # TPDO3 disabled
    with pytest.raises(canopen.SdoAbortedError) as err:
        m.node.sdo[0x1A02][1].raw = 0x60720010             # max torque is not process data
    assert err.value.code == ds.SDO_ABORT_NOT_MAPPABLE
    with pytest.raises(canopen.SdoAbortedError) as err:
        m.node.sdo[ds.ABORT_CONNECTION_OPTION].raw = 9
    assert err.value.code == ds.SDO_ABORT_VALUE_RANGE
    assert len(sim.rejected) == 4


def test_enable_hold_and_malformed_frames_refused(rig):
    sim, m = rig
    m.configure()
    m.net.nmt.state = 'OPERATIONAL'
    m.cycle(0x0F)                                   # enable operation in switch on disabled
    assert m.state() is ds.State.SWITCH_ON_DISABLED
    assert wait_for(lambda: ds.EMCY_COMMAND_REJECTED in m.emcy_codes())
    m.enable()
    held = m.tpdo1()[1]
    for _ in range(50):                              # the motor holds its position in CSP
        m.cycle(0x0F, position=held, settle=0.0)
    assert abs(m.tpdo1()[1] - held) < 0.01 * sim.drives[0].model.scaling.counts_per_rad
    before = len(sim.rejected)
    m.net.send_message(0x201, LAYOUT.rpdo1.pack(0x02, held, 0)[:7])     # 7 bytes of 8
    m.net.send_message(0x401, b'\x01\x02')                              # RPDO3: not enabled
    m.net.send_message(0x80, b'\x01\x02')                               # SYNC with 2 bytes
    assert wait_for(lambda: len(sim.rejected) >= before + 3)
    assert wait_for(lambda: {ds.EMCY_PDO_LENGTH, 0x8240} <= set(m.emcy_codes()))
    m.cycle(0x0F, position=held)
    assert m.state() is ds.State.OPERATION_ENABLED   # the malformed quick stop did nothing


def test_pdos_are_ignored_before_nmt_start(rig):
    sim, m = rig
    m.configure()
    m.net.send_message(0x201, LAYOUT.rpdo1.pack(0x06, 0, 0))
    m.net.send_message(0x80, b'')
    time.sleep(0.05)
    assert not m.received(0x181)
    assert sim.drives[0].model.state is ds.State.SWITCH_ON_DISABLED


def test_host_heartbeat_loss_quick_stops(rig):
    sim, m = rig
    m.configure()
    consumer_ms = 100          # generous: the beats below come from a thread on a loaded machine
    m.node.sdo[ds.HEARTBEAT_CONSUMER][1].raw = HOST << 16 | consumer_ms
    m.node.sdo[ds.ABORT_CONNECTION_OPTION].raw = ds.ABORT_QUICK_STOP
    m.net.nmt.state = 'OPERATIONAL'
    beating = threading.Event()
    last_beat = [0.0]

    def beat():
        while beating.is_set():
            m.net.send_message(0x700 + HOST, b'\x05')
            last_beat[0] = time.monotonic()
            time.sleep(0.005)
    beating.set()
    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        m.enable()
        for _ in range(5):
            m.cycle(0x0F, settle=0.0)
        assert m.state() is ds.State.OPERATION_ENABLED
    finally:
        beating.clear()
        thread.join()
    assert wait_for(lambda: sim.drives[0].model.state is ds.State.QUICK_STOP_ACTIVE)
    assert time.monotonic() - last_beat[0] >= consumer_ms * 1e-3
    assert wait_for(lambda: ds.EMCY_HEARTBEAT in m.emcy_codes())


def test_a_drive_that_fell_behind_answers_the_newest_sync_of_its_backlog(rig):
    sim, m = rig
    m.configure()
    m.net.nmt.state = 'OPERATIONAL'
    m.cycle(0x06)                                    # answering
    replies, superseded = len(m.received(0x181)), sim.superseded_syncs
    with sim.lock:                  # its bus thread waits at the next frame or housekeeping
        for _ in range(20):
            m.net.send_message(0x80, b'')
            time.sleep(0.002)
    # no further SYNC: the backlog's newest is answered (dropping every SYNC that had
    # waited in the queue answered none)
    assert wait_for(lambda: len(m.received(0x181)) > replies)
    assert wait_for(lambda: sim.superseded_syncs - superseded >= 18)
    assert len(m.received(0x181)) - replies <= 2


def test_injected_fault_reported_and_reset(rig):
    sim, m = rig
    m.configure()
    m.net.nmt.state = 'OPERATIONAL'
    m.enable()
    sim.inject_fault(0, 0x2310)
    assert wait_for(lambda: 0x2310 in m.emcy_codes())
    m.cycle(0x0F)
    m.cycle(0x0F)
    assert m.state() is ds.State.FAULT
    assert m.node.sdo[ds.ERROR_CODE].raw == 0x2310
    m.cycle(0x80)
    m.cycle(0x80)
    assert m.state() is ds.State.SWITCH_ON_DISABLED
    assert m.node.sdo[ds.ERROR_CODE].raw == 0


def test_bus_silence_stops_all_traffic(rig):
    sim, m = rig
    m.configure()
    m.net.nmt.state = 'OPERATIONAL'
    m.cycle(0x06)
    sim.set_bus_silence(True)
    n = len(m.frames)
    m.net.send_message(0x80, b'')
    time.sleep(0.05)
    assert len(m.frames) == n
    sim.set_bus_silence(False)
    m.cycle(0x06)
