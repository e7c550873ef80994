"""A bridge core and the simulated drives on one synthetic clock, frames passed at once.

Test helper (no threads, no bus, no rclpy): what vsa_arm_hw.bridge_bus.BridgeBus does
over the wire, done in lockstep so that times are exact ("bus time"):
configure writes the PDO mapping and the settings through each drive's SDO
server (in CiA 301 order), then every ``cycle()`` delivers the bridge's
frames to the drives at t, their replies back to the bridge, and advances t
by the period, with the drives' housekeeping at 1 ms.
"""

from vsa_arm_hw.bridge_core import BridgeCore
from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.params import bridge_config, default_values
from vsa_arm_sim.drive_sim import DriveSimConfig, DriveSimulator, default_wiring

PDO_INVALID = 1 << 31


class FakeBus:
    """A python-can bus stand-in that keeps what is sent."""

    def __init__(self):
        self.sent = []
        self.channel_info = 'lockstep'

    def send(self, msg, timeout=None):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))


class Lockstep:
    def __init__(self, wiring=None, sim_overrides=None, **params):
        self.t = 0.0
        self.bus = FakeBus()
        values = default_values(**{'zeroing.motor_positions': [0.3] * 4, **params})
        self.config = bridge_config(values)
        self.core = BridgeCore(self.config)
        self.sim = DriveSimulator(DriveSimConfig(
            wiring=wiring or default_wiring(power_on_counts=1234),
            initial_motor_positions=(0.3, 0.3, 0.3, 0.3), **(sim_overrides or {})),
            self.bus, clock=lambda: self.t)
        self.sim.boot()
        self.bus.sent.clear()
        self.measurements = []
        self.sent_by_bridge = []
        self.drive_silent = False

    def _write(self, drive, index, subindex, value):
        od = drive.od[index]
        var = od if not hasattr(od, 'subindices') else od[subindex]
        drive.node.sdo.download(index, subindex, var.encode_raw(value))

    def configure(self):
        for i, drive in enumerate(self.sim.drives):
            for lay in self.core.layouts[i].all:
                cob = lay.cob_id(drive.node_id)
                self._write(drive, lay.comm_index, 1, cob | PDO_INVALID)
                self._write(drive, lay.comm_index, 2, lay.transmission_type)
                self._write(drive, lay.map_index, 0, 0)
                for k, e in enumerate(lay.entries, 1):
                    self._write(drive, lay.map_index, k, e.mapping)
                self._write(drive, lay.map_index, 0, len(lay.entries))
                self._write(drive, lay.comm_index, 1, cob)
        counts = [d.inputs[(ds.POSITION_ACTUAL, 0)] for d in self.sim.drives]
        joints = [d.inputs.get((ds.ADDITIONAL_POSITION_ACTUAL, 1), 0) for d in self.sim.drives]
        tensions = [d.inputs.get((0x2200, 0), 0) for d in self.sim.drives]
        thetas = self.core.zero(counts, joints, tensions)
        for i, drive in enumerate(self.sim.drives):
            for index, subindex, value in self.core.drive_settings(i):
                self._write(drive, index, subindex, value)
        self.sim.network.notify(0, bytearray([1, 0]), self.t)        # NMT start all
        return thetas

    def cycle(self, n=1, judge=True):
        for _ in range(n):
            frames = self.core.begin_cycle(self.t, int(self.t * 1e9), judge)
            self.sent_by_bridge += frames
            for cob, data in frames:
                self.sim.network.notify(cob, bytearray(data), 0.0)   # 0: no wall stamp
            self._to_bridge()
            period = self.config.period
            for k in (1, 2):
                self.t += period / 2
                self.sim.tick(self.t)
                self._to_bridge()
        return self.measurements[-1] if self.measurements else None

    def _to_bridge(self):
        sent, self.bus.sent = self.bus.sent, []
        if self.drive_silent:
            return
        for cob, data in sent:
            m = self.core.on_frame(cob, bytearray(data), self.t)
            if m is not None:
                self.measurements.append(m)

    def states(self):
        return [d.state for d in self.core.drives]

    def truth(self):
        return self.sim.snapshot()[1]

    def until(self, predicate, max_cycles=500):
        for k in range(max_cycles):
            if predicate():
                return k
            self.cycle()
        raise AssertionError(f'not reached in {max_cycles} cycles: states {self.states()}')
