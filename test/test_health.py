"""The pure loop-health accounting (vsa_arm_control.health).

Pins: cycles on the nominal period are neither late nor missed and give the
nominal achieved rate; a gap beyond (1 + late_tolerance) periods is one late
cycle and, rounded to n periods, n - 1 missed ones; window counts start again
with each new window while the totals go on; without a nominal rate only the
achieved rate counts; an input never received is awaited (WARN), one older
than its timeout is stale at its own level (ERROR or WARN) and named with its
age, one without a timeout only has its age reported; one older than its
late age is named late (WARN) with its sender before its timeout, listed
in late_inputs, until a new sample comes; a fault is an ERROR
and named first; more missed cycles in the window than 1 % of a second's
are a WARN (fewer are tolerated); the report carries every figure as text;
a paused loop (an idle node) says why while OK, and its next cycle after the
pause is neither late nor missed and opens a window without the idle time.
"""

import math

import pytest

from vsa_arm_control.health import ERROR, OK, WARN, Input, LoopHealth

RATE = 500.0
T = 1.0 / RATE


def run(health, times):
    for t in times:
        health.cycle(t)


def test_cycles_on_the_period_are_on_time_and_give_the_nominal_rate():
    h = LoopHealth(RATE)
    run(h, [10.0 + k * T for k in range(501)])
    assert (h.late, h.missed, h.cycles) == (0, 0, 501)
    assert h.achieved_rate(10.0 + 500 * T) == pytest.approx(501 / 1.0)
    assert h.level(11.0) == (OK, 'running at 500 Hz')


@pytest.mark.parametrize('gap_periods, late, missed', [
    (1.2, 0, 0), (1.3, 1, 0), (1.6, 1, 1), (3.0, 1, 2), (10.4, 1, 9)])
def test_a_gap_is_late_beyond_the_tolerance_and_misses_the_cycles_it_skipped(
        gap_periods, late, missed):
    h = LoopHealth(RATE, late_tolerance=0.25)
    run(h, [0.0, T, T + gap_periods * T])
    assert (h.late, h.missed) == (late, missed)


def test_windows_restart_while_totals_go_on():
    h = LoopHealth(RATE)
    run(h, [0.0, T, 4 * T])                           # 2 missed: tolerated (<= 1 % of 1 s)
    assert h.level(4 * T)[0] == OK
    run(h, [10 * T])                                  # 5 more: 7 > 5
    level, message = h.level(10 * T)
    assert level == WARN and '7 missed cycles' in message
    first = dict(h.report(10 * T, new_window=True).values)
    assert (first['missed_cycles'], first['late_cycles'], first['cycles']) == ('7', '2', '4')
    run(h, [11 * T, 12 * T])
    second = dict(h.report(12 * T).values)
    assert (second['missed_cycles'], second['missed_cycles_total']) == ('0', '7')
    assert second['cycles'] == '2' and second['cycles_total'] == '6'
    assert float(second['rate_achieved_hz']) == pytest.approx(2 / (2 * T))
    assert h.level(12 * T)[0] == OK


def test_without_a_nominal_rate_only_the_rate_counts():
    h = LoopHealth(None)
    run(h, [0.0, 0.001, 0.5, 0.501])
    assert (h.late, h.missed) == (0, 0)
    assert h.level(0.6) == (OK, 'running')
    assert dict(h.report(0.501).values)['rate_nominal_hz'] == ''


def test_inputs_awaited_stale_at_their_level_or_age_only():
    h = LoopHealth(RATE, [Input('motor_states', 0.1), Input('motor_setpoint', 1.0, WARN),
                          Input('joint_setpoint')])
    level, message = h.level(0.0)
    assert level == WARN and 'waiting for motor_states' in message \
        and 'waiting for motor_setpoint' in message and 'joint_setpoint' not in message
    h.received('motor_states', 1.0)
    h.received('motor_setpoint', 1.0)
    assert h.level(1.05)[0] == OK
    assert h.ages(1.05) == {'motor_states': pytest.approx(0.05),
                            'motor_setpoint': pytest.approx(0.05), 'joint_setpoint': None}
    level, message = h.level(1.25)
    assert level == ERROR and message == 'motor_states stale: 0.250 s old (timeout 0.1 s)'
    assert h.stale(1.25) == ['motor_states']
    h.received('motor_states', 2.45)
    level, message = h.level(2.5)
    assert level == WARN and message.startswith('motor_setpoint stale: 1.500 s old')
    h.received('joint_setpoint', 0.0)
    assert h.level(2.5)[0] == WARN                   # an age-only input is never stale
    values = dict(h.report(2.5).values)
    assert values['joint_setpoint_age_s'] == '2.5' and values['stale_inputs'] == 'motor_setpoint'
    h.set_timeout('motor_setpoint', 10.0)
    assert h.level(2.5)[0] == OK


def test_the_inputs_may_run_on_another_clock():
    h = LoopHealth(RATE, [Input('shoulder_m1', 0.25)])
    h.received('shoulder_m1', 3.0)                   # simulated time of the state it answers
    assert h.level(1000.0, input_now=3.2)[0] == OK   # wall time 1000 s: irrelevant
    assert h.level(1000.0, input_now=3.3)[0] == ERROR


def test_a_fault_is_an_error_named_first():
    h = LoopHealth(RATE, [Input('motor_states', 0.1)])
    h.received('motor_states', 0.0)
    h.fault = 'plant stopped at t = 1.000 s: non-finite q1 = nan'
    level, message = h.level(0.5)
    assert level == ERROR and message.startswith('plant stopped') and 'motor_states stale' \
        in message


def test_report_values_are_text_with_units_in_the_keys():
    h = LoopHealth(RATE, [Input('joint_states', 0.1)])
    run(h, [0.0, T])
    h.received('joint_states', T)
    report = h.report(T, extra=[('real_time_factor', 0.5)])
    keys = [k for k, _ in report.values]
    assert keys[:3] == ['rate_nominal_hz', 'rate_achieved_hz', 'window_s']
    assert 'joint_states_age_s' in keys and keys[-1] == 'real_time_factor'
    assert all(isinstance(v, str) for _, v in report.values)
    assert dict(report.values)['rate_nominal_hz'] == '500'
    assert math.isnan(LoopHealth(RATE).achieved_rate(0.0))


def test_an_input_older_than_its_late_age_is_named_late_with_its_sender_before_its_timeout():
    h = LoopHealth(RATE, [Input('shoulder_m1', 0.25, late=0.05, source='shoulder_m1_pid'),
                          Input('joint_setpoint')])
    h.received('shoulder_m1', 1.0)
    assert h.late_inputs(1.04) == {} and h.level(1.04)[0] == OK
    assert h.late_inputs(1.06) == {'shoulder_m1': pytest.approx(0.06)}
    level, message = h.level(1.06)
    assert level == WARN
    assert message == 'shoulder_m1 late: 0.060 s old (shoulder_m1_pid not answering)'
    assert dict(h.report(1.06).values)['late_inputs'] == 'shoulder_m1'
    level, message = h.level(1.3)                     # past the timeout: stale at its level
    assert level == ERROR and message.startswith('shoulder_m1 stale: 0.300 s old')
    assert h.late_inputs(1.3) == {'shoulder_m1': pytest.approx(0.3)}
    h.received('shoulder_m1', 1.3)
    assert h.late_inputs(1.3) == {} and dict(h.report(1.3).values)['late_inputs'] == ''


def test_a_pause_is_no_gap_and_says_why_until_the_next_cycle():
    h = LoopHealth(RATE)
    run(h, [0.0, T])
    h.pause('idle: nobody listens')
    assert h.level(5.0) == (OK, 'idle: nobody listens')
    run(h, [5.0 + k * T for k in range(251)])          # 5 s later: no late, no missed
    assert (h.late, h.missed) == (0, 0)
    assert h.level(5.5) == (OK, 'running at 500 Hz')
    assert h.achieved_rate(5.5) == pytest.approx(502.0)   # the idle time not in it
    run(h, [5.5 + 3 * T])                             # an ordinary gap still counts
    assert (h.late, h.missed) == (1, 2)
