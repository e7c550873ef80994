"""The launcher's judgement of /diagnostics (vsa_arm_bringup.watch), pure.

Pins: the loop figures are the plant's newest report over a full window
(a level-change report over a few ms is not the loop rate); missed cycles
are warned about, named per node, only above 1 % of at least 500 cycles and
at most once per warn period; a real-time factor below 0.99 is warned about;
a node silent for silence_timeout is stalled once, again only after it spoke
and fell silent anew; one naming a stale input for stale_timeout is
stalled once per run of staleness; a node that never reported is never
judged; forget() starts a node afresh, and so does started(names, pid),
after which a report naming another process (``pid``: the predecessor's,
delivered late) is dropped while one of that process, or one naming no
process, counts; an input a node names late is a
warning line at once (not throttled), once per run of lateness.
"""

from vsa_arm_bringup.watch import SuiteWatch


def values(cycles=0, missed=0, window=1.0, rate=500.0, rtf=1.0, stale='', nominal='500'):
    return {'cycles_total': str(cycles), 'missed_cycles_total': str(missed),
            'window_s': str(window), 'rate_achieved_hz': str(rate), 'rate_nominal_hz': nominal,
            'real_time_factor': str(rtf), 'stale_inputs': stale}


def test_loop_figures_come_from_full_windows_of_the_plant():
    w = SuiteWatch(['joint_sim'])
    assert w.loop() is None
    w.update(0.0, 'decoupler', 0, 'running', values(rate=250.0))
    assert w.loop() is None
    w.update(1.0, 'joint_sim', 0, 'running', values(rate=498.5, rtf=0.997))
    w.update(1.01, 'joint_sim', 1, '1 missed', values(rate=700.0, window=0.01, rtf=1.4))
    assert w.loop() == (498.5, 500.0, 0.997)
    w.update(2.0, 'joint_sim', 0, 'running', values(rate=1500.0, nominal='', rtf=3.0))
    assert w.loop() == (1500.0, None, 3.0)


def test_missed_cycles_warn_above_one_percent_per_node_throttled():
    w = SuiteWatch(['joint_sim'], warn_period=10.0)
    w.update(0.0, 'joint_sim', 0, '', values(0, 0))
    w.update(0.0, 'decoupler', 0, '', values(0, 0))
    w.update(1.0, 'joint_sim', 1, '', values(200, 5))          # 5 of 205: too few cycles yet
    assert w.warnings(1.0) == []
    w.update(2.0, 'joint_sim', 1, '', values(495, 10))         # 10 of 505: 2 %
    w.update(2.0, 'decoupler', 0, '', values(500, 2))          # 0.4 %: tolerated
    lines = w.warnings(2.0)
    assert len(lines) == 1 and 'missed loop cycles (joint_sim 10 of 505)' in lines[0]
    w.update(3.0, 'joint_sim', 1, '', values(990, 30))
    assert w.warnings(3.0) == []                               # throttled
    assert 'joint_sim 20 of 515' in w.warnings(12.0)[0]


def test_a_late_input_is_a_line_at_once_naming_the_node_once_per_run():
    w = SuiteWatch(['joint_sim'], warn_period=10.0)
    w.update(0.0, 'joint_sim', 1, '', values(495, 10))
    w.warnings(0.0)                                            # (the throttle now runs)
    late = 'shoulder_m1 late: 0.052 s old (shoulder_m1_pid not answering)'
    w.update(1.0, 'joint_sim', 1, late, {**values(500, 10), 'late_inputs': 'shoulder_m1'})
    assert w.warnings(1.0) == [f'joint_sim: {late}']
    w.update(1.1, 'joint_sim', 1, late, {**values(500, 10), 'late_inputs': 'shoulder_m1'})
    assert w.warnings(1.1) == []                               # the same run of lateness
    both = {**values(500, 10), 'late_inputs': 'shoulder_m1,elbow_m1'}
    w.update(1.2, 'joint_sim', 1, 'both late', both)
    assert w.warnings(1.2) == ['joint_sim: both late']         # a new one joined
    w.update(1.3, 'joint_sim', 0, 'running', {**values(500, 10), 'late_inputs': ''})
    w.update(1.4, 'joint_sim', 1, late, {**values(500, 10), 'late_inputs': 'shoulder_m1'})
    assert w.warnings(1.4) == [f'joint_sim: {late}']           # late again


def test_a_slow_simulation_is_warned_about():
    w = SuiteWatch(['joint_sim'])
    w.update(1.0, 'joint_sim', 0, '', values(rtf=0.995))
    assert w.warnings(1.0) == []
    w.update(2.0, 'joint_sim', 0, '', values(rtf=0.48, nominal=''))
    assert w.warnings(2.0) == ['simulated time runs slower than real time (0.48x)']


def test_the_plants_first_window_the_suites_start_is_not_judged_slow():
    w = SuiteWatch(['joint_sim'], warn_period=0.0)
    w.update(1.0, 'joint_sim', 0, '', {**values(470, rtf=0.94), 'cycles': '470'})
    assert w.warnings(1.0) == []                                  # its first window
    w.update(2.0, 'joint_sim', 0, '', {**values(940, rtf=0.94), 'cycles': '470'})
    assert w.warnings(2.0) == ['simulated time runs slower than real time (0.94x)']


def test_silence_and_persistent_staleness_stall_once():
    w = SuiteWatch(['joint_sim'], silence_timeout=3.0, stale_timeout=6.0)
    assert w.stalled(100.0) == []                                # nobody reported yet
    w.update(0.0, 'joint_sim', 0, 'running', values())
    w.update(0.0, 'shoulder_m1_pid', 2, 'motor_states stale: 0.2 s old', values(stale='x'))
    assert w.stalled(2.9) == []
    assert w.stalled(3.0) == [('joint_sim', 'no /diagnostics for 3.0 s'),
                              ('shoulder_m1_pid', 'no /diagnostics for 3.0 s')]
    assert w.stalled(4.0) == []                                  # named once
    for t in range(5, 12):                                       # it speaks again, still stale
        w.update(float(t), 'shoulder_m1_pid', 2, 'motor_states stale: 5 s old',
                 values(stale='motor_states'))
    assert w.stalled(10.0) == []                                 # stale since 5 s
    assert w.stalled(11.0) == [('shoulder_m1_pid', 'motor_states stale: 5 s old (for 6.0 s)')]
    assert w.stalled(11.5) == []
    w.update(12.0, 'shoulder_m1_pid', 0, 'running', values())    # recovered ...
    w.update(13.0, 'shoulder_m1_pid', 2, 'stale again', values(stale='motor_states'))
    w.update(19.0, 'shoulder_m1_pid', 2, 'stale again', values(stale='motor_states'))
    assert w.stalled(19.0) == [('shoulder_m1_pid', 'stale again (for 6.0 s)')]
    w.forget('shoulder_m1_pid')
    assert 'shoulder_m1_pid' not in w.nodes and w.stalled(30.0) == []


def test_after_a_restart_only_the_new_process_reports_count():
    w = SuiteWatch(['joint_sim'], silence_timeout=3.0, stale_timeout=6.0)
    w.update(0.0, 'decoupler', 0, 'running', {'pid': '100'})
    w.started(['decoupler', 'shoulder_m1_pid'], 200)
    assert w.nodes == {}
    w.update(0.5, 'decoupler', 0, 'running', {'pid': '100'})   # the old process's, late
    assert 'decoupler' not in w.nodes and w.stalled(10.0) == []
    w.update(5.0, 'decoupler', 0, 'running', {'pid': '200'})
    w.update(5.0, 'shoulder_m1_pid', 0, 'running', {})         # names no process: counts
    assert w.stalled(7.9) == []
    assert w.stalled(8.0) == [('decoupler', 'no /diagnostics for 3.0 s'),
                              ('shoulder_m1_pid', 'no /diagnostics for 3.0 s')]
