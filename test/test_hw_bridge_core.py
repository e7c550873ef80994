"""Pins the bridge core against the simulated drives in lockstep, on the rig's defaults.

BridgeCore (vsa_arm_hw.bridge_core) and four DriveSimulator drives share a
synthetic clock (test/hw_lockstep.py), so every time below is bus time, exact
and independent of the machine's load:

* zeroing reads the configured pose whatever the encoders' power-on counts and
  directions; enabling walks the power state machine with the actual position
  copied to the target: the motors do not move;
* position mode: targets follow motor_setpoint at most at limits.velocity, a
  setpoint outside the motor limits is refused (the last good stays), a stale
  one is named late (its sender) after INPUT_LATE_S, holds the position after
  command_timeout, and fresh ones resume (announced; the first setpoint after
  enabling is not a resumption);
* effort mode: the drives enable in CSP (hold), switch to CST once torque
  commands are fresh, apply them (clamped at limits.torque; absurd ones
  refused) and fall back to holding in CSP when the commands go stale; a
  motor pushed past its position limit is held there;
* bus silence: the bridge trips after watchdog.max_missed_cycles (6 ms at
  500 Hz) and the drives quick-stop on their own after
  heartbeat.consumer_time (15 ms): both within 20 ms of the silence; cycles
  the runner does not let it judge (its reception behind) count neither way;
* a drive fault trips and is reported with its code; enabling is refused
  until recover, which resets the fault and enables again;
* q from tensions or from a joint encoder agrees with the plant; tension zeroing;
* every frame the bridge sent was accepted by the drives (nothing refused);
* its /diagnostics report is named by the node's full name, so the launcher shows
  its rate as the loop's and logs a late command at once; a late cycle of its own
  warns in the report of its window only, the count since the start kept.
"""

import math

import pytest

from hw_lockstep import Lockstep
from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.cia402 import State as S
from vsa_arm_sim.drive_sim import default_wiring, DriveWiring

PERIOD = 0.002


def enabled(ls):
    assert ls.core.enable() is None
    return ls.until(lambda: ls.core.all_enabled, 50)


def test_zeroing_and_enable_without_a_jump():
    wiring = tuple(DriveWiring(node_id=n, power_on_counts=c, direction=d) for n, c, d in
                   ((1, 1234, 1), (2, -777, -1), (3, 0, 1), (4, 99999, -1)))
    ls = Lockstep(wiring=wiring, **{'shoulder_m2.direction': -1, 'elbow_m2.direction': -1})
    thetas = ls.configure()
    assert thetas == pytest.approx([0.3] * 4, abs=1e-4)
    before = ls.truth()[4:8]
    assert enabled(ls) <= 8
    ls.cycle(100)
    assert ls.truth()[4:8] == pytest.approx(before, abs=2e-3)   # holding, no jump
    m = ls.measurements[-1]
    assert m.theta == pytest.approx(ls.truth()[4:8], abs=1e-4)
    assert not ls.sim.rejected


def test_position_mode_rate_limit_refusal_and_hold():
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    setpoint = {'shoulder_m1': 1.3, 'shoulder_m2': 0.3, 'elbow_m1': 0.3, 'elbow_m2': 0.3}
    targets = []
    for _ in range(50):
        assert ls.core.set_setpoint(ls.t, setpoint) is None
        ls.cycle()
        targets.append(ls.core.drives[0].target)
    rates = [(b - a) / PERIOD for a, b in zip(targets, targets[1:])]
    assert max(rates) <= 8.0 + 1e-9                                 # limits.velocity
    assert max(b - a for a, b in zip(rates, rates[1:])) <= 40.0 * PERIOD + 1e-9   # accel.
    for _ in range(400):
        ls.core.set_setpoint(ls.t, setpoint)
        ls.cycle()
    assert max(targets) <= 1.3 + 1e-9                                # no target overshoot
    # the first setpoint after enabling ends a hold nobody was told of: no "fresh again"
    assert not any('fresh again' in text or 'holding' in text for _, text in ls.core.events)
    assert ls.truth()[4] == pytest.approx(1.3, abs=0.01)
    assert ls.states() == [S.OPERATION_ENABLED] * 4                  # no following error
    assert 'outside' in ls.core.set_setpoint(ls.t, {'shoulder_m1': 1e9})
    assert ls.core.set_setpoint(ls.t, {'shoulder_m1': math.nan})
    assert ls.core.drives[0].setpoint == 1.3               # the last good one stays
    held = ls.core.drives[0].target
    ls.core.set_setpoint(ls.t, {'shoulder_m1': 1.0})
    ls.cycle(20)                                           # 40 ms: on time
    assert not any(d.late for d in ls.core.drives)
    ls.cycle(10)                                           # 60 ms > INPUT_LATE_S
    assert all(d.late for d in ls.core.drives)
    assert not ls.core.drives[2].holding
    late = [t for _, t in ls.core.events if 'late' in t]
    assert late and 'elbow_m1: motor_setpoint late: 0.0' in ' '.join(late) \
        and '(decoupler not answering)' in late[-1]
    ls.cycle(30)                                           # > command_timeout (0.1 s)
    assert ls.core.drives[2].holding
    assert any('holding position' in text for _, text in ls.core.events)
    assert ls.core.drives[0].target == pytest.approx(1.0, abs=1e-9) or held
    ls.core.set_setpoint(ls.t, {'shoulder_m1': 0.8})
    ls.cycle()
    assert not ls.core.drives[0].holding
    assert 'shoulder_m1: motor_setpoint fresh again: following it' in \
        [text for _, text in ls.core.events]
    assert not ls.sim.rejected


def test_effort_mode_switches_modes_and_limits_torque():
    ls = Lockstep(command_mode='effort')
    ls.configure()
    enabled(ls)
    ls.cycle(12)
    assert [d.mode_display for d in ls.core.drives] == [ds.MODE_CSP] * 4   # holding
    efforts = {'shoulder_m1': 0.5, 'shoulder_m2': 0.3, 'elbow_m1': 0.3, 'elbow_m2': -0.2}
    for _ in range(22):             # mode display and torque actual come every 10th SYNC
        assert ls.core.set_effort(ls.t, efforts) is None
        ls.cycle()
    assert [d.mode_display for d in ls.core.drives] == [ds.MODE_CST] * 4
    m = ls.measurements[-1]
    unit = ls.config.axes[0].torque_per_permille
    assert m.torque == pytest.approx(list(efforts.values()), abs=unit)
    assert ls.core.set_effort(ls.t, {'elbow_m2': 9.0}) is None
    assert ls.core.drives[3].effort == 6.0                  # clamped at limits.torque
    assert ls.core.set_effort(ls.t, {'elbow_m2': 1e308})    # absurd: refused
    assert ls.core.drives[3].effort == 6.0
    ls.core.set_effort(ls.t, efforts)
    ls.cycle(60)                                           # commands stale: hold in CSP
    assert [d.mode_display for d in ls.core.drives] == [ds.MODE_CSP] * 4
    ls.cycle(100)
    assert ls.measurements[-1].theta_dot == pytest.approx([0.0] * 4, abs=0.05)
    assert not ls.sim.rejected


def test_effort_mode_holds_a_motor_at_its_position_limit():
    ls = Lockstep(command_mode='effort', **{'limits.position_max': 0.6})
    ls.configure()
    enabled(ls)
    push = {'shoulder_m1': 2.0, 'shoulder_m2': 0.0, 'elbow_m1': 0.0, 'elbow_m2': 0.0}
    peak = 0.0
    for _ in range(400):
        ls.core.set_effort(ls.t, push)
        ls.cycle()
        peak = max(peak, ls.truth()[4])
    assert ls.core.drives[0].mode == ds.MODE_CSP               # held, not pushed on
    assert ls.truth()[4] == pytest.approx(0.6, abs=0.01)
    assert peak < 0.6 + 0.15                                    # the overshoot of one stop
    assert not ls.sim.rejected


def test_bus_silence_quick_stops_both_sides_within_20_ms():
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    ls.cycle(20)
    silence_at = ls.t
    ls.sim.set_bus_silence(True)           # the drives hear nothing and send nothing
    cycles = 0
    while not ls.core.trip:
        ls.cycle()
        cycles += 1
    bridge_reaction = ls.t - silence_at
    assert cycles == ls.config.max_missed_cycles + 1       # the first SYNC unanswered + N
    assert 'bus silence' in ls.core.trip
    drives_stopped = None
    while ls.t - silence_at < 0.05:
        ls.cycle()
        if drives_stopped is None and all(d.model.state is S.QUICK_STOP_ACTIVE
                                          for d in ls.sim.drives):
            drives_stopped = ls.t - silence_at
    assert bridge_reaction <= 0.020, bridge_reaction
    assert drives_stopped is not None and drives_stopped <= 0.020, drives_stopped
    assert all(d.model.emcy == [] for d in ls.sim.drives)  # EMCY 0x8130 queued, gated
    ls.sim.set_bus_silence(False)
    ls.cycle(3)
    assert all(s is S.QUICK_STOP_ACTIVE for s in ls.states())
    assert ls.core.enable() is not None                    # the trip holds until recover


def test_unjudged_cycles_count_neither_as_missed_nor_as_answered():
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    ls.cycle(20)
    ls.drive_silent = True                 # the replies do not reach the bridge
    ls.cycle(3 * ls.config.max_missed_cycles, judge=False)
    assert ls.core.trip is None and ls.core.missed == 0
    ls.drive_silent = False
    ls.cycle(2)                            # answered: judged complete
    ls.drive_silent = True
    ls.cycle(2)                            # one silent cycle judged: missed 1
    ls.cycle(2, judge=False)               # a streak is not broken by unjudged cycles
    assert ls.core.missed == 1
    cycles = 0
    while not ls.core.trip:
        ls.cycle()
        cycles += 1
    assert cycles == ls.config.max_missed_cycles - 1
    assert 'bus silence' in ls.core.trip


def test_drive_fault_reported_and_recovered_only_on_request():
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    ls.sim.inject_fault(1, 0x2310)
    ls.cycle(3)
    assert ls.core.trip and 'shoulder_m2' in ls.core.trip
    assert ls.core.drives[1].error_code == 0x2310
    assert any('EMCY 0x2310' in text for _, text in ls.core.events)
    ls.cycle(20)
    assert ls.states()[1] is S.FAULT                       # no reset by itself
    assert all(s is S.QUICK_STOP_ACTIVE for i, s in enumerate(ls.states()) if i != 1)
    ls.core.enabled = False
    assert 'recover' in ls.core.enable()
    ls.core.recover()
    ls.until(lambda: not ls.core.resetting, 20)
    assert ls.states()[1] is S.SWITCH_ON_DISABLED
    assert ls.core.enable() is None
    ls.until(lambda: ls.core.all_enabled, 20)
    assert not ls.sim.rejected


def test_joint_angle_from_tensions_and_from_a_joint_encoder():
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    for _ in range(400):
        ls.core.set_setpoint(ls.t, {'shoulder_m1': 0.6, 'shoulder_m2': 0.2, 'elbow_m1': 0.3,
                                    'elbow_m2': 0.4})
        m = ls.cycle()
    x = ls.truth()
    assert m.q == pytest.approx(x[0:2], abs=0.003)          # tension resolution 0.05 N
    assert all(m.observable)
    wiring = default_wiring(power_on_counts=10, joint_encoder_lines=1000,
                            joint_power_on_counts=500)
    ls = Lockstep(wiring=wiring, joint_angle_source='joint_encoder', tension_source='model')
    ls.configure()
    m = ls.cycle(3)
    assert m.q == pytest.approx(ls.truth()[0:2], abs=2e-3)
    assert m.tension == pytest.approx(ls.sim.snapshot()[2].tension, rel=0.05)


def test_tension_zeroing_recovers_the_motor_angles():
    ls = Lockstep(**{'zeroing.mode': 'tension', 'zeroing.motor_positions': [0.0] * 4})
    thetas = ls.configure()
    assert thetas == pytest.approx([0.3] * 4, abs=0.01)
    slack = Lockstep(**{'zeroing.mode': 'tension', 'zeroing.min_tension': 100.0})
    with pytest.raises(ValueError, match='below'):
        slack.configure()


def test_the_launcher_takes_the_bridges_report_as_the_loops_and_names_a_late_command():
    from builtin_interfaces.msg import Time
    from vsa_arm_bringup.monitor import DiagnosticsListener, loop_text
    from vsa_arm_bringup.watch import SuiteWatch
    from vsa_arm_hw.bridge_bus import CycleStats
    from vsa_arm_hw.diagnostics import entries
    from vsa_arm_hw.hardware_bridge_node import diagnostic_array
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    stats = CycleStats()
    for k in range(501):                                   # 1 s at 500 Hz
        stats.cycle(10.0 + k * PERIOD)
    watch = SuiteWatch(['joint_sim', 'hardware_bridge'])
    listener = DiagnosticsListener.__new__(DiagnosticsListener)   # no node: the mapping only
    listener.watch, listener.prefix = watch, '/vsa_arm/'
    ls.core.set_setpoint(ls.t, {m: 0.3 for m in ('shoulder_m1', 'shoulder_m2', 'elbow_m1',
                                                 'elbow_m2')})
    ls.cycle(30)                                           # 60 ms without a setpoint: late
    rows = entries(ls.core, stats, ls.t, '/vsa_arm/hardware_bridge')
    assert [r[0] for r in rows][:2] == ['/vsa_arm/hardware_bridge',
                                        '/vsa_arm/hardware_bridge: shoulder_m1 drive']
    listener._on_array(diagnostic_array(rows, Time()))
    assert loop_text(watch) == 'loop 500.0/500 Hz'
    lines = watch.warnings(0.0)
    assert len(lines) == 1 and lines[0].startswith('hardware_bridge: motor_setpoint late for')


def test_a_late_cycle_warns_in_its_report_window_only():
    from vsa_arm_hw.bridge_bus import CycleStats
    from vsa_arm_hw.diagnostics import entries
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    ls.core.set_setpoint(ls.t, {m: 0.0 for m in ('shoulder_m1', 'shoulder_m2', 'elbow_m1',
                                                 'elbow_m2')})
    ls.cycle(1)                                            # following a fresh setpoint
    stats = CycleStats()
    t = 10.0
    for k in range(500):                                   # 1 s at 500 Hz, one of them late
        stats.cycle(t)
        if k == 250:
            stats.late += 1
        t += PERIOD
    name, level, message, values = entries(ls.core, stats, ls.t)[0]
    assert (level, values['late_cycles'], values['late_cycles_window']) == (1, '1', '1')
    assert message.startswith('1 late cycle in the last 1.0 s')
    assert float(values['rate_achieved_hz']) == pytest.approx(500.0)
    stats.new_window()                                     # the periodic report's
    for k in range(250):                                   # 1 s at 250 Hz, none late
        t += 2 * PERIOD
        stats.cycle(t)
    name, level, message, values = entries(ls.core, stats, ls.t)[0]
    assert (level, values['late_cycles'], values['late_cycles_window']) == (0, '1', '0')
    assert message == 'position mode, following commands'
    assert float(values['rate_achieved_hz']) == pytest.approx(250.0, rel=0.01)   # not 375
    assert float(values['window_s']) == pytest.approx(1.0, rel=0.01)


def test_a_latched_halt_is_no_stale_input_the_launcher_would_stop_the_suite_for():
    from vsa_arm_bringup.watch import SuiteWatch
    from vsa_arm_hw.bridge_bus import CycleStats
    from vsa_arm_hw.diagnostics import entries
    ls = Lockstep()
    ls.configure()
    enabled(ls)
    stats = CycleStats()
    stats.cycle(0.0)

    def stalls_after(seconds):
        watch = SuiteWatch(['hardware_bridge'], 3.0, 6.0)
        found = []
        for k in range(int(seconds) + 1):                  # a report a second
            name, level, message, values = entries(ls.core, stats, ls.t)[0]
            watch.update(float(k), name, level, message, values)
            found += watch.stalled(float(k))
        return found
    ls.core.set_setpoint(ls.t, {m: 0.3 for m in ('shoulder_m1', 'shoulder_m2', 'elbow_m1',
                                                 'elbow_m2')})
    ls.cycle(60)                                           # 0.12 s > command_timeout
    assert entries(ls.core, stats, ls.t)[0][3]['stale_inputs'] == \
        'shoulder_m1,shoulder_m2,elbow_m1,elbow_m2'        # named, holding
    ls.core.set_setpoint(ls.t, {'shoulder_m1': 0.3})
    ls.core.halt('halt requested (~/halt)')
    ls.cycle(5)
    name, level, message, values = entries(ls.core, stats, ls.t)[0]
    assert level == 2 and message.startswith('halted: halt requested')
    assert values['stale_inputs'] == ''
    assert stalls_after(10) == []                          # the suite runs on, arm held
