"""The motor_pid node in-process with real rclpy (vsa_arm_control.motor_pid_node).

Pins: each motor_command equals what the pure PID predicts from the same
setpoint/state samples (dt from the motor_states stamps, the setpoint's effort
as feed-forward torque), and ~/pid_state carries its terms in PID_STATE_FIELDS
order; gains changed through the parameter service take effect mid-run; a bad
gain set is rejected with a reason and nothing changes (also atomically, as a
whole); no command at all before the first setpoint; on the plant's time
(time_source motor_states) the timeouts count in state stamps, not wall time; stale motor
state -> no more commands, then a bumpless restart (integral kept); stale setpoint -> hold the
last setpoint without velocity feed-forward; bad input is rejected and the
last good input stays; the setpoint is polled: the state that follows a new
setpoint takes it; /diagnostics counts the answered states and names a stale
motor_states (ERROR); the PIDs of one process decode equal bytes once, and
each judges only its own entry (NaN, range, repeated name); OwnEntry's quick
check of a message with known names agrees with own_entries. The rules
themselves: test_motor_control.py.

Lockstep, no timing assertions: each state carries a unique stamp and the
test waits for the command stamped with it.
"""

import math

from numpy.testing import assert_allclose
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control import motor_pid_node
from vsa_arm_control.motor_pid_node import PID_STATE_FIELDS, MotorPidNode
from vsa_arm_control.pid import Gains, Pid, gains_with
from vsa_arm_control.rates import LOOP_PERIOD_S
from vsa_arm_control.ros_common import joint_state

MOTORS = ['shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2']
MOTOR = 'elbow_m1'                      # not the default, so the name is really used
NODE = f'/vsa_arm/{MOTOR}_pid'
T0_NS = 1_000_000_000_000             # 1000 s: a clearly non-zero stamp
DT = LOOP_PERIOD_S                    # s, the sim's step (first_sample_dt's default)
DT_NS = round(DT * 1e9)


class Rig:
    """A motor_pid node, a probe and lockstep helpers."""

    def __init__(self, ros, **parameters):
        overrides = {'motor': MOTOR, 'motor_state_timeout': 30.0,
                     'motor_setpoint_timeout': 30.0}
        overrides.update(parameters)
        self.ros = ros
        self.node = ros.add(MotorPidNode, node_name=f'{MOTOR}_pid', namespace='/vsa_arm',
                            parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in overrides.items()])
        self.probe = ros.probe()
        self.commands = self.probe.listen('motor_command', JointState)
        self.pid_states = self.probe.listen(f'{MOTOR}_pid/pid_state', Float64MultiArray)
        self.setpoint_pub = self.probe.publisher('motor_setpoint', JointState)
        self.state_pub = self.probe.publisher('motor_states', JointState)
        ros.wait_for_subscribers(self.setpoint_pub)
        ros.wait_for_subscribers(self.state_pub)
        ros.wait_for_publishers(self.probe, '/vsa_arm/motor_command')
        # pid_state is published while subscribed: wait until the node knows of us.
        assert ros.spin_until(lambda: self.node.pid_state_listeners.count > 0)
        self.k = 0

    def send_setpoint(self, position, velocity=0.0, effort=0.0, motors=MOTORS):
        """Publish θ_d (own motor = position, others 0) and wait until the node has it."""
        values = [position if m == MOTOR else 0.0 for m in motors]
        speeds = [velocity if m == MOTOR else 0.0 for m in motors]
        efforts = [effort if m == MOTOR else 0.0 for m in motors]
        self.setpoint_pub.publish(joint_state(motors, values, speeds, efforts))
        assert self.ros.spin_until(
            lambda: self.node.control.setpoint_value == (position, velocity, effort))

    def stamp(self, k):
        sec, nanosec = divmod(T0_NS + k * DT_NS, 1_000_000_000)
        return sec, nanosec

    def send_state(self, theta, theta_dot=None, names=MOTORS, wait=True):
        """Publish sample k with θ (own motor) and return the command stamped with it."""
        self.k += 1
        sec, nanosec = self.stamp(self.k)
        msg = joint_state(names, [theta if m == MOTOR else 0.0 for m in names],
                          [] if theta_dot is None else
                          [theta_dot if m == MOTOR else 0.0 for m in names])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        self.state_pub.publish(msg)
        if not wait:
            return None
        return self.wait_command((sec, nanosec))

    def wait_command(self, stamp):
        def found():
            for msg in reversed(self.commands):
                if (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp:
                    return msg
            return None
        msg = self.ros.spin_until(found)
        assert msg is not None, f'no motor_command stamped {stamp}'
        assert list(msg.name) == [MOTOR]
        assert len(msg.effort) == 1
        return msg.effort[0]

    def wait_pid_state(self, terms):
        """Wait until the newest ~/pid_state carries ``terms`` (PID_STATE_FIELDS order);
        return it. One is published with each command once the node knows of our
        subscription; the watchdog's zero-torque commands from before that have none,
        so the two streams are not paired by count."""
        def matches():
            return self.pid_states and \
                all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
                    for a, b in zip(self.pid_states[-1].data, terms))
        assert self.ros.spin_until(matches), \
            f'last pid_state {self.pid_states[-1].data if self.pid_states else None} != {terms}'
        return list(self.pid_states[-1].data)


TRAJECTORY = [(0.00, 0.0), (0.01, 0.5), (0.03, 1.0), (0.06, 1.2), (0.08, 0.6),
              (0.09, 0.2), (0.095, 0.0), (0.10, -0.1)]


def test_commands_match_the_pure_pid_and_gains_change_mid_run(ros):
    rig = Rig(ros)
    mirror = Pid(Gains())
    rig.send_state(0.0, 0.0, wait=False)            # no setpoint yet: no command at all
    assert ros.spin_until(lambda: rig.node.health.core.cycles == 1)     # it was handled
    unanswered = rig.stamp(rig.k)
    rig.send_setpoint(0.2, 0.4)
    dt = DT_NS * 1e-9
    for n, (theta, theta_dot) in enumerate(TRAJECTORY):
        expected = mirror.update(0.2, theta, dt, 0.4, theta_dot)
        assert_allclose(rig.send_state(theta, theta_dot), expected, rtol=1e-12, atol=1e-12)
    state = rig.wait_pid_state(list(mirror.terms))
    assert len(state) == len(PID_STATE_FIELDS)
    # commands come in order: one for the first state would have come before these
    assert unanswered not in [(m.header.stamp.sec, m.header.stamp.nanosec) for m in rig.commands]

    results = ros.set_parameters(NODE, {'gains.p': 80.0, 'gains.d': 3.0,
                                        'gains.antiwindup_strategy': 'back_calculation'})
    assert all(r.successful for r in results), [r.reason for r in results]
    mirror.set_gains(gains_with(mirror.gains, {'p': 80.0, 'd': 3.0,
                                               'antiwindup_strategy': 'back_calculation'}))
    for theta, theta_dot in TRAJECTORY:
        expected = mirror.update(0.2, theta, dt, 0.4, theta_dot)
        assert_allclose(rig.send_state(theta, theta_dot), expected, rtol=1e-12, atol=1e-12)
    # without a measured velocity the node differentiates θ (filtered), like the PID
    for theta, _ in TRAJECTORY:
        expected = mirror.update(0.2, theta, dt, 0.4, None)
        assert_allclose(rig.send_state(theta), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('changes, reason', [
    ({'gains.i_clamp_min': 0.5}, 'i_clamp_min'),          # descriptor range: <= 0
    ({'gains.antiwindup_strategy': 'bogus'}, 'antiwindup_strategy: must be one of'),
    ({'gains.p': -1.0}, 'gains.p'),
    ({'gains.d': 'stiff'}, 'Wrong parameter type'),      # rclpy's own type check
])
def test_bad_gains_are_rejected_and_nothing_changes(ros, changes, reason):
    rig = Rig(ros)
    names = [f'gains.{n}' for n in Gains.__dataclass_fields__]
    before = ros.get_parameters(NODE, names)
    results = ros.set_parameters(NODE, changes)
    assert not results[0].successful
    assert reason in results[0].reason, results[0].reason
    assert ros.get_parameters(NODE, names) == before
    assert rig.node.control.pid.gains == Gains()
    rig.send_setpoint(0.1)
    assert_allclose(rig.send_state(0.0, 0.0), Pid(Gains()).update(0.1, 0.0, DT, 0.0, 0.0),
                    rtol=1e-12)


def test_atomic_gain_set_is_validated_as_a_whole(ros):
    rig = Rig(ros)
    names = ['gains.p', 'gains.u_clamp_max', 'gains.u_clamp_min',
             'gains.tracking_time_constant']
    ok = _set_atomically(ros, {'gains.u_clamp_max': 4.0, 'gains.u_clamp_min': -2.0})
    assert ok.successful, ok.reason
    gains = rig.node.control.pid.gains
    assert gains.u_clamp_max == 4.0 and gains.u_clamp_min == -2.0
    before = ros.get_parameters(NODE, names)
    # each value passes its own range; together the output clamp is empty
    bad = _set_atomically(ros, {'gains.u_clamp_max': 0.0, 'gains.u_clamp_min': 0.0})
    assert not bad.successful and 'u_clamp_min < u_clamp_max' in bad.reason, bad.reason
    # one good, one bad: neither is applied
    bad = _set_atomically(ros, {'gains.p': 10.0, 'gains.tracking_time_constant': -1.0})
    assert not bad.successful and 'tracking_time_constant' in bad.reason, bad.reason
    assert ros.get_parameters(NODE, names) == before
    assert rig.node.control.pid.gains.p == Gains().p


def _set_atomically(ros, values):
    client_node = ros.add(Node, node_name='atomic_client')
    client = client_node.create_client(SetParametersAtomically,
                                       f'{NODE}/set_parameters_atomically')
    assert ros.spin_until(client.service_is_ready)
    request = SetParametersAtomically.Request()
    request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    future = client.call_async(request)
    assert ros.spin_until(future.done)
    return future.result().result


def test_stale_state_stops_commanding_then_restarts_bumplessly(ros):
    rig = Rig(ros)                                    # state_timeout 30 s while we run
    rig.send_setpoint(0.01)                           # p e = 8 N m: saturated, no i
    mirror = Pid(Gains())
    for _ in range(3):
        assert_allclose(rig.send_state(0.009, 0.0), mirror.update(0.01, 0.009, DT, 0.0, 0.0),
                        rtol=1e-12)
    i_term = rig.node.control.pid.i_term
    assert i_term > 0.0
    # no more states, and a short timeout: the watchdog notices, the node stops commanding
    assert ros.set_parameters(NODE, {'motor_state_timeout': 0.05})[0].successful
    clock = rig.node.get_clock()
    start = clock.now()
    assert ros.spin_until(lambda: (clock.now() - start).nanoseconds > 0.2e9)
    count = len(rig.commands)
    ros.spin_for(0.2)
    assert len(rig.commands) == count                 # blind: nothing is commanded
    assert rig.node.control.pid.i_term == i_term      # the integral is kept
    # fresh state again: derivative memory and dt restart (nominal first dt)
    mirror.reset(save_i_term=True)
    assert_allclose(rig.send_state(0.009, 0.0), mirror.update(0.01, 0.009, DT, 0.0, 0.0),
                    rtol=1e-12)


def test_setpoint_effort_is_fed_forward(ros):
    rig = Rig(ros)
    rig.send_setpoint(0.2, 0.1, effort=1.25)
    mirror = Pid(Gains())
    expected = mirror.update(0.2, 0.199, DT, 0.1, 0.0, 1.25)
    assert_allclose(rig.send_state(0.199, 0.0), expected, rtol=1e-12)
    state = dict(zip(PID_STATE_FIELDS, rig.wait_pid_state(list(mirror.terms))))
    assert state['feedforward'] == pytest.approx(Gains().velocity_feedforward * 0.1 + 1.25)


def test_stale_setpoint_holds_the_last_setpoint_without_feedforward(ros):
    rig = Rig(ros, motor_setpoint_timeout=0.05)
    rig.send_setpoint(0.3, 2.0)
    clock = rig.node.get_clock()
    start = clock.now()
    # let the setpoint age past the timeout (a lower bound, not a timed assertion)
    assert ros.spin_until(lambda: (clock.now() - start).nanoseconds > 0.1e9)
    expected = Pid(Gains()).update(0.3, 0.1, DT, 0.0, 0.0)     # theta_dot_d dropped
    assert_allclose(rig.send_state(0.1, 0.0), expected, rtol=1e-12)
    assert expected != 0.0


def test_a_new_setpoint_is_taken_by_the_next_state_not_only_by_the_watchdog(ros, monkeypatch):
    # motor_setpoint is polled: the watchdog (here every 15 s, longer than this
    # test's discovery waits) does not take it in time, so the command answering
    # the state shows the state callback took it.
    monkeypatch.setattr(motor_pid_node, 'WATCHDOG_MAX_PERIOD_S', 3600.0)
    rig = Rig(ros, motor_state_timeout=60.0)
    seen = rig.probe.listen('motor_setpoint', JointState)
    ros.wait_for_subscribers(rig.setpoint_pub, count=2)     # the node and the probe
    values = [0.3 if m == MOTOR else 0.0 for m in MOTORS]
    rig.setpoint_pub.publish(joint_state(MOTORS, values))
    # delivered to the probe: the same writer has delivered it to the node's reader
    assert ros.spin_until(lambda: len(seen) == 1)
    assert rig.node.control.setpoint_value is None    # waiting in the reader, not taken yet
    expected = Pid(Gains()).update(0.3, 0.0, DT, 0.0, 0.0)
    assert_allclose(rig.send_state(0.0, 0.0), expected, rtol=1e-12)
    assert rig.node.control.setpoint_value == (0.3, 0.0, 0.0)


@pytest.mark.parametrize('topic, bad', [
    ('motor_states', dict(theta=math.nan)),
    ('motor_states', dict(names=['shoulder_m1', 'shoulder_m2'])),     # own motor missing
    ('motor_setpoint', dict(position=math.nan)),
    ('motor_setpoint', dict(motors=['shoulder_m1'])),                 # own motor missing
    ('motor_setpoint', dict(lengths=True)),                           # 3 values, 4 names
])
def test_bad_input_is_rejected_and_the_last_good_input_stays(ros, topic, bad):
    rig = Rig(ros)
    rig.send_setpoint(0.2)
    mirror = Pid(Gains())
    assert_allclose(rig.send_state(0.05, 0.0), mirror.update(0.2, 0.05, DT, 0.0, 0.0),
                    rtol=1e-12)
    if topic == 'motor_states':
        rig.send_state(bad.get('theta', 0.5), 0.0, names=bad.get('names', MOTORS), wait=False)
    elif 'lengths' in bad:
        rig.setpoint_pub.publish(joint_state(MOTORS, [0.9, 0.9, 0.9]))
    else:
        motors = bad.get('motors', MOTORS)
        rig.setpoint_pub.publish(joint_state(motors, [bad.get('position', 0.9)] * len(motors)))
    assert ros.spin_until(lambda: rig.node.rejected_counts[topic] == 1)
    assert rig.node.control.setpoint_value == (0.2, 0.0, 0.0)
    # the bad state produced no command; the next good one continues the same PID
    # (its dt spans the rejected sample: two steps of the stamps)
    dt = 2 * DT if topic == 'motor_states' else DT
    assert_allclose(rig.send_state(0.06, 0.0), mirror.update(0.2, 0.06, dt, 0.0, 0.0),
                    rtol=1e-12)


def test_motor_parameter_is_read_only(ros):
    rig = Rig(ros)
    results = ros.set_parameters(NODE, {'motor': 'shoulder_m1'})
    assert not results[0].successful
    assert rig.node.motor == MOTOR


def test_diagnostics_count_answers_and_name_a_stale_state(ros):
    rig = Rig(ros, motor_state_timeout=0.05)
    rig.probe.listen('/diagnostics', DiagnosticArray)

    def mine():
        return rig.probe.statuses(NODE)
    rig.send_setpoint(0.01)
    for _ in range(5):
        rig.send_state(0.009, 0.0)
    errors = ros.spin_until(lambda: [s for s in mine() if s.level == DiagnosticStatus.ERROR])
    assert errors and 'motor_states stale' in errors[-1].message
    values = {kv.key: kv.value for kv in errors[-1].values}
    assert values['stale_inputs'] == 'motor_states'
    assert float(values['rate_nominal_hz']) == pytest.approx(1.0 / DT)
    assert int(values['cycles_total']) == 5


def test_on_the_plants_time_timeouts_count_in_state_stamps(ros):
    rig = Rig(ros, time_source='motor_states', motor_state_timeout=0.01,
              motor_setpoint_timeout=2.5 * DT)
    mirror = Pid(Gains())
    rig.send_state(0.009, 0.0, wait=False)          # the plant's time starts here
    assert ros.spin_until(lambda: rig.node.health.core.cycles == 1)
    rig.send_setpoint(0.01, 0.5)                      # taken at that state's stamp
    assert_allclose(rig.send_state(0.009, 0.0), mirror.update(0.01, 0.009, DT, 0.5, 0.0),
                    rtol=1e-12)
    ros.spin_for(0.1)                                 # 10 x motor_state_timeout of wall time
    assert rig.node.health.core.stale(rig.node.health.now()) == []
    # dt from the stamps, no restart: the watchdog saw no stale state (the plant's time
    # stood still); the setpoint is 2 steps old: still fresh, its velocity fed forward
    assert_allclose(rig.send_state(0.009, 0.0), mirror.update(0.01, 0.009, DT, 0.5, 0.0),
                    rtol=1e-12)
    # 3 steps old (> 2.5 DT): held, without velocity
    assert_allclose(rig.send_state(0.009, 0.0), mirror.update(0.01, 0.009, DT, 0.0, 0.0),
                    rtol=1e-12)


def test_the_pids_of_a_process_decode_each_message_once_and_judge_their_own_entry(monkeypatch):
    from rclpy.serialization import serialize_message
    from vsa_arm_control.motor_control import INPUT_RANGES
    calls = []
    real = motor_pid_node.read_joint_state
    monkeypatch.setattr(motor_pid_node, 'read_joint_state', lambda raw: calls.append(1) or
                        real(raw))
    monkeypatch.setattr(motor_pid_node, '_DECODED', {})
    good = serialize_message(joint_state(MOTORS, [0.1, 0.2, math.nan, 0.4], [0.0] * 4))
    same = bytes(bytearray(good))                   # equal bytes, another object
    ranges = INPUT_RANGES['motor_states']
    first = motor_pid_node.shared_decode('motor_states', good)
    assert motor_pid_node.shared_decode('motor_states', same) is first and len(calls) == 1
    assert motor_pid_node.own_entries(first, 'shoulder_m2', ranges, 'motor_states') == \
        [0.2, 0.0, None]
    with pytest.raises(ValueError, match=r'motor_states.position: non-finite value nan'):
        motor_pid_node.own_entries(first, 'elbow_m1', ranges, 'motor_states')
    far = serialize_message(joint_state(MOTORS, [0.1, 200.0, 0.3, 0.4]))
    with pytest.raises(ValueError, match=r'motor_states.position: shoulder_m2 = 200 rad '
                                         r'outside \[-100, 100\] rad'):
        motor_pid_node.own_entries(motor_pid_node.shared_decode('motor_states', far),
                                   'shoulder_m2', ranges, 'motor_states')
    assert len(calls) == 2                            # new bytes: decoded anew
    twice = motor_pid_node.shared_decode('x', serialize_message(
        joint_state(['elbow_m1', 'elbow_m1'], [0.1, 0.2])))
    with pytest.raises(ValueError, match=r"name: 2 entries for 'elbow_m1'"):
        motor_pid_node.own_entries(twice, 'elbow_m1', ranges)


@pytest.mark.parametrize('names, position, velocity, effort', [
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [], []),
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [1.0, 2.0, 3.0, 4.0], [0.5, 0.5, 0.5, 0.5]),
    (MOTORS, [math.nan, 0.2, 0.3, 0.4], [math.inf] * 4, []),   # others' NaN: not ours
    (MOTORS, [0.1, 0.2, math.nan, 0.4], [], []),
    (MOTORS, [0.1, 0.2, math.inf, 0.4], [], []),
    (MOTORS, [0.1, 0.2, -100.5, 0.4], [], []),
    (MOTORS, [0.1, 0.2, 100.0, 0.4], [0.0, 0.0, 1000.0, 0.0], [0.0, 0.0, -60.0, 0.0]),
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [0.0, 0.0, -math.inf, 0.0], []),
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [], [0.0, 0.0, 60.1, 0.0]),
    (MOTORS, [0.1, 0.2, 0.3], [], []),                         # a length mismatch
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [0.0] * 5, []),
    (MOTORS, [0.1, 0.2, 0.3, 0.4], [], [0.0] * 3),
    (MOTORS, [], [0.0] * 4, []),
    (['elbow_m1', 'shoulder_m1'], [0.3, 0.1], [], []),         # other names, other index
    (['elbow_m1', 'elbow_m1'], [0.3, 0.1], [], []),
    (['shoulder_m1'], [0.1], [], []),
])
def test_own_entry_reads_what_own_entries_accepts_and_refuses_with_its_reason(
        names, position, velocity, effort):
    from rclpy.serialization import serialize_message
    from vsa_arm_control.motor_control import INPUT_RANGES
    for topic in INPUT_RANGES:
        entry = motor_pid_node.OwnEntry(topic, MOTOR)
        # first a good message with the usual names, so the quick check is the one used
        good = joint_state(MOTORS, [0.0] * 4, stamp=None)
        assert entry.read(serialize_message(good))[1] == 0.0
        msg = joint_state(names, position, velocity, effort)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
        raw = serialize_message(msg)
        try:
            expected = (12_000_000_345, *motor_pid_node.own_entries(
                motor_pid_node.shared_decode(topic, raw), MOTOR, INPUT_RANGES[topic], topic))
        except ValueError as exc:
            with pytest.raises(ValueError) as refused:
                entry.read(raw)
            assert str(refused.value) == str(exc)
        else:
            assert entry.read(raw) == expected
            assert entry.read(bytes(bytearray(raw))) == expected      # and again, quickly
