"""Pins vsa_arm_hw.bridge_bus.BridgeBus's one bus thread against simulated drives on a
python-can virtual bus (no rclpy).

Whatever holds up the bridge's handling of the drives' replies (here the owner's
publishing, on_measurement, blocks for 1 s once) holds up its SYNC cycle too: the
replies that came meanwhile are read before their cycle is judged, so the stall
costs late cycles and a warning naming it, no reply counts as missed and the
watchdog does not trip. (With a receive thread of its own, starved while the cycle
thread ran on, every cycle of such a stall counted as bus silence.)
"""

import threading
import time
import uuid

from vsa_arm_hw.bridge_bus import BridgeBus
from vsa_arm_hw.bus import open_bus
from vsa_arm_hw.params import bridge_config, default_values
from vsa_arm_sim.drive_sim import DriveSimConfig, DriveSimulator, default_wiring

STALL_S = 1.0
MAX_MISSED = 250           # 0.5 s at 500 Hz: a stall of STALL_S would trip it twice over


def wait(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def test_a_held_up_bus_thread_costs_late_cycles_not_missed_replies():
    channel = f'bridge_bus_test_{uuid.uuid4().hex}'
    sim = DriveSimulator(DriveSimConfig(wiring=default_wiring(power_on_counts=1234),
                                        initial_motor_positions=(0.3, 0.3, 0.3, 0.3)),
                         open_bus('virtual', channel)).start()
    config = bridge_config(default_values(**{
        'bus.interface': 'virtual', 'bus.channel': channel,
        'zeroing.motor_positions': [0.3] * 4, 'watchdog.max_missed_cycles': MAX_MISSED,
        'heartbeat.consumer_time': 3 * STALL_S}))      # the drives let the stall pass
    stall, stalled, done = threading.Event(), threading.Event(), threading.Event()
    events = []

    def on_measurement(_m):
        if stall.is_set() and not stalled.is_set():
            stalled.set()
            time.sleep(STALL_S)
            done.set()

    bus = BridgeBus(config, on_measurement, lambda level, text: events.append((level, text)))
    try:
        bus.connect()
        bus.configure()
        assert bus.enable(10.0) is None, bus.core.trip
        late_before = bus.stats.late
        stall.set()
        assert wait(done.is_set, 30.0)
        cycle = bus.core.cycle
        assert wait(lambda: bus.core.cycle > cycle + MAX_MISSED, 30.0)   # and on after it
        assert bus.core.trip is None, bus.core.trip
        assert bus.core.all_enabled
        assert bus.stats.late > late_before
        assert any(level == 'warn' and 'late: the bus thread was held up' in text
                   for level, text in events), events
    finally:
        bus.shutdown()
        sim.stop()
