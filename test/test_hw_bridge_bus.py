"""Pins vsa_arm_hw.bridge_bus.BridgeBus's two threads against simulated drives on a
python-can virtual bus (no rclpy).

When the reception thread is held up (here the owner's publishing, on_measurement,
blocks for 1 s once) the cycle thread goes on sending SYNCs and heartbeats, and
does not judge the cycles whose replies wait unread in the receive queue: no reply
counts as missed, the watchdog does not trip, the drives stay enabled, and the delay
is named in a warning. (Judging them, the bridge counted a starved reception thread
as bus silence.) Held up for the cycles of ``heartbeat.consumer_time`` it trips,
naming the reception, not the drives. A bus that does not open (no such
SocketCAN interface) is a ConfigureError naming the bus and what to check.
"""

import threading
import time
import uuid

import pytest

from polling import wait_for
from vsa_arm_hw.bridge_bus import BridgeBus, ConfigureError
from vsa_arm_hw.bus import open_bus
from vsa_arm_hw.params import bridge_config, default_values
from vsa_arm_sim.drive_sim import DriveSimConfig, DriveSimulator, default_wiring

STALL_S = 1.0
MAX_MISSED = 100           # 0.2 s at 500 Hz: judged, a stall of STALL_S would trip it


def held_up_reception(consumer_time):
    """Run the bridge on the drives, hold its reception up STALL_S once; (trip, events,
    drives all enabled at the end)."""
    channel = f'bridge_bus_test_{uuid.uuid4().hex}'
    sim = DriveSimulator(DriveSimConfig(wiring=default_wiring(power_on_counts=1234),
                                        initial_motor_positions=(0.3, 0.3, 0.3, 0.3)),
                         open_bus('virtual', channel)).start()
    config = bridge_config(default_values(**{
        'bus.interface': 'virtual', 'bus.channel': channel,
        'zeroing.motor_positions': [0.3] * 4, 'watchdog.max_missed_cycles': MAX_MISSED,
        'heartbeat.consumer_time': consumer_time}))
    stall, done = threading.Event(), threading.Event()
    events = []

    def on_measurement(_m):
        if stall.is_set() and not done.is_set():
            time.sleep(STALL_S)
            done.set()

    bus = BridgeBus(config, on_measurement, lambda level, text: events.append((level, text)))
    try:
        bus.connect()
        bus.configure()
        assert bus.enable(10.0) is None, bus.core.trip
        stall.set()
        assert wait_for(done.is_set, 30.0)
        cycle = bus.core.cycle
        assert wait_for(lambda: bus.core.cycle > cycle + MAX_MISSED, 30.0)   # and on after it
        return bus.core.trip, events, all(d.model.state.name == 'OPERATION_ENABLED'
                                          for d in sim.drives)
    finally:
        bus.shutdown()
        sim.stop()


def test_a_held_up_reception_leaves_its_cycles_unjudged_and_is_named():
    trip, events, enabled = held_up_reception(consumer_time=3 * STALL_S)
    assert trip is None, trip
    assert enabled                      # the heartbeats went on
    assert any(level == 'warn' and text.startswith('reception behind the bus')
               for level, text in events), events


def test_a_reception_behind_for_the_consumer_time_trips_naming_it():
    trip, _events, _enabled = held_up_reception(consumer_time=0.3)
    assert trip is not None and trip.startswith('reception behind the bus'), trip


def test_a_bus_that_does_not_open_is_a_configure_error_naming_it():
    config = bridge_config(default_values(**{'bus.interface': 'socketcan',
                                             'bus.channel': 'vsa_arm_no_can9'}))
    bus = BridgeBus(config, lambda _m: None, lambda level, text: None)
    with pytest.raises(ConfigureError) as err:
        bus.connect()
    text = str(err.value)
    assert text.startswith('cannot open the CAN bus (socketcan vsa_arm_no_can9): ')
    assert 'ip link set vsa_arm_no_can9 up type can bitrate 1000000' in text
    assert 'vsa_arm lifecycle hardware_bridge configure' in text
    bus.shutdown()
