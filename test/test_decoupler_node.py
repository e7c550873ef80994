"""Pins the decoupler node over real rclpy, in-process.

It waits for measured state and then holds it; a stiffness set through the
parameter service changes the published motor angles as eq. 15 predicts once
the reference is there; out-of-range (and, with policy 'reject', infeasible)
stiffness is refused with a reason and nothing changes; NaN, wrong lengths,
unknown names, setpoints beyond the joint limits (1e9 rad included) and absurd
velocities are refused and the node keeps publishing; a setpoint moves the
reference within the trajectory limits; the setpoint timeout holds; the
installed params file loads through rcl; /diagnostics names stale
joint_states (ERROR) with the rate against update_rate and the node's
process id, and reports the recovery; on the plant's time (time_source
joint_states) it updates once per period of joint_states stamps, stamps its
output with them, and answers a repeated stamp with its last output;
joint_sample's quick read of a plain joint_states agrees with the full input
check on every kind of message.
"""

import math
import os
import time

import numpy as np
from numpy.testing import assert_allclose
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control import config, model
from vsa_arm_control.decoupler import FLAG_HOLDING, FLAG_STIFFNESS_ADJUSTED, STATUS_FIELDS
from vsa_arm_control.decoupler_node import DecouplerNode
from vsa_arm_control.equilibrium import decouple, stiffness_of_motors
from vsa_arm_control.model import ArmParams, MOTORS
from vsa_arm_control.rates import LOOP_RATE_HZ
from vsa_arm_control.ros_common import joint_state
from vsa_arm_bringup.testing import RosHarness

P = ArmParams()
NODE = '/vsa_arm/decoupler'
# A held arm (joint_states do not follow): no integral, fast stiffness changes.
FAST = {'trajectory.max_stiffness_rate': [1000.0, 1000.0],
        'trajectory.max_stiffness_acceleration': [1.0e4, 1.0e4],
        'trajectory.max_stiffness_jerk': [1.0e6, 1.0e6],
        'load_integral_time': 0.0}


class Bench:
    """A decoupler fed with a fake measured state, and a probe on its outputs."""

    def __init__(self, ros, q=(0.3, -0.2), theta=(0.6, 0.4, 0.5, 0.5), overrides=None,
                 publish_state=True):
        self.ros = ros
        self.node = ros.add(DecouplerNode, namespace='/vsa_arm',
                            parameter_overrides=overrides or [])
        self.probe = ros.probe()
        self.motor = self.probe.listen('motor_setpoint', JointState)
        self.status = self.probe.listen('decoupler/status', Float64MultiArray, depth=1000)
        self.setpoint = self.probe.publisher('joint_setpoint', JointState)
        self.stiffness = self.probe.publisher('stiffness_setpoint', Float64MultiArray)
        self.js = self.probe.publisher('joint_states', JointState)
        self.ms = self.probe.publisher('motor_states', JointState)
        for pub in (self.js, self.ms, self.setpoint, self.stiffness):
            ros.wait_for_subscribers(pub)
        self.q = np.array(q)
        self.theta = theta
        if publish_state:
            self.publish_state()
            assert ros.spin_until(lambda: self.motor, timeout=10.0)

    def publish_state(self, q=None):
        if q is not None:
            self.q = np.array(q)
        self.js.publish(joint_state(['shoulder', 'elbow'], self.q, [0.0, 0.0], [0.0, 0.0]))
        self.ms.publish(joint_state(MOTORS, self.theta, [0.0] * 4, [0.0] * 4))

    def status_row(self, joint_index):
        msg = self.status[-1]
        n = len(STATUS_FIELDS)
        return dict(zip(STATUS_FIELDS, msg.data[joint_index * n:(joint_index + 1) * n]))

    def settle(self, predicate, timeout=10.0):
        """Spin until predicate(latest motor_setpoint, bench) holds on a fresh message."""
        def check():
            if not self.status or not self.motor:
                return False
            return predicate(self.motor[-1], self)
        assert self.ros.spin_until(check, timeout=timeout), 'decoupler did not settle'
        return self.motor[-1]


def expected_theta(q, stiffness):
    load = model.gravity_torques(P, q[0], q[1])
    return np.concatenate([decouple(P, q[j], stiffness[j], load[j]) for j in range(2)])


def close_to(theta_expected, tol=1e-7):
    return lambda msg, _: np.allclose(msg.position, theta_expected, atol=tol, rtol=0.0)


def overrides(values):
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def test_waits_for_state_then_holds_it(ros):
    bench = Bench(ros, publish_state=False, overrides=overrides({'load_integral_time': 0.0}))
    ros.spin_for(0.3)
    assert bench.motor == []            # nothing measured yet: nothing published
    bench.publish_state()
    assert ros.spin_until(lambda: bench.motor, timeout=10.0)
    first = bench.motor[0]
    assert list(first.name) == list(MOTORS)
    # It holds the measured q (its equilibrium under gravity is q, eq. 14) at about the
    # stiffness the motors give (eq. 12; raised at the stiffness rate if infeasible).
    load = model.gravity_torques(P, *bench.q)
    for j in range(2):
        th1, th2 = first.position[2 * j:2 * j + 2]
        assert model.equilibrium(P, th1, th2, load[j]) == pytest.approx(bench.q[j], abs=1e-6)
        k = model.stiffness_from_sum(P, th1 + th2)
        k_meas = stiffness_of_motors(P, *bench.theta[2 * j:2 * j + 2])
        assert k_meas - 1e-9 <= k <= 5.0 + 1e-9          # on its way to K_d = 5
    # ... with the spring load as feed-forward torque, and no motion.
    assert all(e > 0.0 for e in first.effort)
    assert_allclose(first.velocity, 0.0, atol=1e-6)


def test_stiffness_parameter_changes_theta_as_eq15_predicts(ros):
    bench = Bench(ros, overrides=overrides(FAST))
    results = ros.set_parameters(NODE, {'shoulder.stiffness': 7.5, 'elbow.stiffness': 5.0})
    assert all(r.successful for r in results), [r.reason for r in results]
    msg = bench.settle(close_to(expected_theta(bench.q, [7.5, 5.0])))
    assert model.stiffness_from_sum(P, msg.position[0] + msg.position[1]) == \
        pytest.approx(7.5, abs=1e-6)
    assert ros.get_parameters(NODE, ['shoulder.stiffness'])['shoulder.stiffness'] == 7.5


@pytest.mark.parametrize('value', [20.0, 0.1])
def test_out_of_range_stiffness_is_refused_and_nothing_changes(ros, value):
    bench = Bench(ros, overrides=overrides(FAST))
    settled = bench.settle(close_to(expected_theta(bench.q, [5.0, 5.0])))
    result = ros.set_parameters(NODE, {'shoulder.stiffness': value})[0]
    assert not result.successful
    # rclpy's descriptor range check or the schema: either names the field and range.
    assert 'shoulder.stiffness' in result.reason and 'range' in result.reason
    assert ros.get_parameters(NODE, ['shoulder.stiffness'])['shoulder.stiffness'] == 5.0
    ros.spin_for(0.2)
    assert_allclose(bench.motor[-1].position, settled.position, atol=1e-6)


def test_reject_policy_refuses_infeasible_stiffness_with_the_interval(ros):
    bench = Bench(ros, q=(1.0, 0.0), overrides=overrides({**FAST, 'stiffness_policy': 'reject'}))
    bench.settle(lambda _m, b: True)
    result = ros.set_parameters(NODE, {'shoulder.stiffness': 2.0})[0]
    assert not result.successful
    assert 'infeasible' in result.reason and 'feasible [' in result.reason


def test_nearest_policy_raises_stiffness_and_reports_it(ros):
    bench = Bench(ros, q=(1.0, 0.0), overrides=overrides(FAST))
    assert ros.set_parameters(NODE, {'shoulder.stiffness': 2.0})[0].successful

    def raised(_msg, b):
        row = b.status_row(0)
        return row['stiffness_requested'] == 2.0 and \
            int(row['flags']) & FLAG_STIFFNESS_ADJUSTED and \
            row['stiffness_effective'] == pytest.approx(row['stiffness_min'], rel=1e-3)
    bench.settle(raised)
    row = bench.status_row(0)
    assert row['stiffness_min'] > 3.3
    assert row['tension_margin'] >= -1e-6     # both tendons keep the minimum tension


def test_stiffness_setpoint_topic_sets_the_parameters_nan_keeps(ros):
    bench = Bench(ros, overrides=overrides(FAST))
    bench.stiffness.publish(Float64MultiArray(data=[math.nan, 3.0]))
    bench.settle(close_to(expected_theta(bench.q, [5.0, 3.0])))
    assert ros.get_parameters(NODE, ['elbow.stiffness'])['elbow.stiffness'] == 3.0
    bench.stiffness.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))     # wrong length
    bench.stiffness.publish(Float64MultiArray(data=[50.0, math.nan]))    # out of range
    ros.spin_for(0.3)
    assert ros.get_parameters(NODE, ['shoulder.stiffness', 'elbow.stiffness']) == \
        {'shoulder.stiffness': 5.0, 'elbow.stiffness': 3.0}


def _with_velocity(names, position, velocity):
    msg = joint_state(names, position)
    msg.velocity = [float(v) for v in velocity]
    return msg


@pytest.mark.parametrize('bad', [
    joint_state(['shoulder'], [math.nan]),
    joint_state(['shoulder', 'elbow'], [0.1]),
    joint_state(['wrist'], [0.1]),
    joint_state(['shoulder', 'shoulder'], [0.1, 0.2]),
    joint_state([], []),
    joint_state(['shoulder'], [1e9]),
    joint_state(['elbow'], [2.5]),
    _with_velocity(['shoulder'], [0.4], [1e3]),
])
def test_bad_joint_setpoints_are_refused_and_the_node_keeps_running(ros, bad):
    bench = Bench(ros, overrides=overrides({**FAST, 'damping_ratio': 0.0}))
    settled = bench.settle(close_to(expected_theta(bench.q, [5.0, 5.0])))
    bench.setpoint.publish(bad)
    count = len(bench.motor)
    assert ros.spin_until(lambda: len(bench.motor) > count + 20)
    # unchanged (to what the settling tolerance leaves of a still-converging filter)
    assert_allclose(bench.motor[-1].position, settled.position, atol=1e-6)
    # A good setpoint afterwards is followed (the held arm follows the reference).
    bench.setpoint.publish(joint_state(['elbow'], [0.25]))
    bench.publish_state((bench.q[0], 0.25))
    bench.settle(close_to(expected_theta([bench.q[0], 0.25], [5.0, 5.0])))


def test_joint_setpoint_moves_the_reference_within_the_trajectory_limits(ros):
    bench = Bench(ros, overrides=overrides({**FAST, 'damping_ratio': 0.0,
                                            'trajectory.max_velocity': [0.5, 3.0]}))
    bench.settle(lambda _m, b: True)
    bench.setpoint.publish(joint_state(['shoulder'], [0.6]))
    start = time.monotonic()

    def there(_m, b):
        return b.status_row(0)['q_command'] == pytest.approx(0.6, abs=1e-9)
    bench.settle(there)
    # 0.3 rad at <= 0.5 rad/s takes >= 0.6 s (a loaded machine only makes it later)
    assert time.monotonic() - start >= 0.6
    q_cmd = np.array([m.data[0] for m in bench.status])
    assert np.all(np.diff(q_cmd) >= -1e-12)                    # no jump back, no overshoot
    ros.spin_for(1.0)          # a stiffness raised on the way is given back slowly
    assert bench.motor[-1].velocity[0] == pytest.approx(0.0, abs=1e-6)   # at rest there


def test_setpoint_timeout_holds_the_reference(ros):
    bench = Bench(ros, overrides=overrides({**FAST, 'damping_ratio': 0.0,
                                            'trajectory.max_velocity': [0.2, 3.0],
                                            'setpoint_timeout': 0.2}))
    bench.setpoint.publish(joint_state(['shoulder'], [1.5]))

    def holding(_msg, b):
        return int(b.status_row(0)['flags']) & FLAG_HOLDING
    bench.settle(holding)
    ros.spin_for(0.8)                                   # the hold brakes to rest
    held = bench.status_row(0)['q_command']
    ros.spin_for(0.3)
    assert bench.status_row(0)['q_command'] == pytest.approx(held, abs=1e-9)
    assert held < 1.0     # stopped on the way, did not go on to the target


def test_installed_params_file_loads_through_rcl():
    path = str(config.find_params_file())
    with RosHarness(args=['--ros-args', '--params-file', path]) as ros:
        node = ros.add(DecouplerNode, namespace='/vsa_arm')
        assert node.get_parameter('update_rate').value == 500.0
        assert node.get_parameter('model.spring.a').value == 48040.0
        assert node.get_parameter('shoulder.stiffness').value == 5.0
        assert node.core.params == ArmParams()


def test_read_only_joints_cannot_change(ros):
    ros.add(DecouplerNode, namespace='/vsa_arm')
    result = ros.set_parameters(NODE, {'joints': ['a', 'b']})[0]
    assert not result.successful


def test_diagnostics_report_the_rate_and_name_stale_joint_states(ros):
    bench = Bench(ros, overrides=overrides({'joint_states_timeout': 0.05}))
    bench.probe.listen('/diagnostics', DiagnosticArray)
    # one state only: it goes stale after 50 ms, and the node says so (ERROR, named)

    def stale():
        return [s for s in bench.probe.statuses(NODE) if s.level == DiagnosticStatus.ERROR]
    found = ros.spin_until(stale, timeout=10.0)
    assert found and 'joint_states stale' in found[-1].message
    values = {kv.key: kv.value for kv in found[-1].values}
    assert float(values['rate_nominal_hz']) == LOOP_RATE_HZ
    assert values['stale_inputs'] == 'joint_states'
    assert float(values['joint_states_age_s']) > 0.05
    assert values['pid'] == str(os.getpid())        # the launcher tells processes apart
    # states flowing again: back to OK, reported at once (not only once a second)
    timer = bench.probe.create_timer(0.005, bench.publish_state)
    assert ros.spin_until(lambda: bench.probe.statuses(NODE)[-1].level == DiagnosticStatus.OK,
                          timeout=10.0)
    timer.cancel()


def test_on_the_plants_time_it_updates_once_per_period_of_stamps(ros):
    bench = Bench(ros, publish_state=False, overrides=overrides(
        {'time_source': 'joint_states', 'load_integral_time': 0.0}))
    assert bench.node.timer is None                     # no timer: the stamps drive it
    half = round(0.5e9 / LOOP_RATE_HZ)                  # states at twice the update rate
    bench.ms.publish(joint_state(MOTORS, bench.theta, [0.0] * 4, [0.0] * 4))
    assert ros.spin_until(lambda: bench.node.take_polled(bench.node._motor_states_sub) or
                          bench.node.theta is not None, timeout=10.0)

    def state(k):
        sec, nanosec = divmod(k * half, 1_000_000_000)
        msg = joint_state(['shoulder', 'elbow'], bench.q, [0.0, 0.0], [0.0, 0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        bench.js.publish(msg)
    for k in range(1, 8):
        state(k)
    assert ros.spin_until(lambda: len(bench.motor) == 4, timeout=10.0)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in bench.motor]
    assert stamps == [k * half for k in (1, 3, 5, 7)]   # one update per period, at its stamp
    state(7)                                # the newest state republished: the same output
    assert ros.spin_until(lambda: len(bench.motor) == 5, timeout=10.0)
    assert bench.motor[-1].header.stamp == bench.motor[-2].header.stamp
    assert list(bench.motor[-1].position) == list(bench.motor[-2].position)


def test_the_infeasible_stiffness_warning_names_where_k_goes():
    from types import SimpleNamespace
    from vsa_arm_control.decoupler_node import infeasible_warnings

    def st(requested, flags=1):
        return SimpleNamespace(flags=flags, stiffness_requested=requested, stiffness_min=4.83,
                               stiffness_max=10.0, stiffness_aimed=8.0)
    low, high = infeasible_warnings(['shoulder', 'elbow'], [st(4.0), st(12.0)])
    assert low.startswith('shoulder: stiffness 4 N m/rad not feasible') and \
        low.endswith('raised to 4.83')
    assert high.endswith('lowered to 10')
    # a transient raise of a feasible K_d (flag set on the way) is not warned about
    assert list(infeasible_warnings(['shoulder'], [st(6.0)])) == []
    assert list(infeasible_warnings(['shoulder'], [st(4.0, flags=0)])) == []


def test_joint_sample_reads_every_message_as_the_full_check_does():
    """The quick read of an in-order, in-range joint_states gives what checked_joint_state
    gives; anything else (reordered, partly empty, out of range, NaN, repeated or unknown
    names) is reordered or refused with checked_joint_state's reason."""
    from vsa_arm_control.decoupler import INPUT_RANGES
    from vsa_arm_control.decoupler_node import joint_sample
    from vsa_arm_control.inputs import checked_joint_state
    from rclpy.serialization import serialize_message
    from vsa_arm_control.ros_common import read_joint_state

    def checked(raw, joints):
        msg = read_joint_state(raw)
        got = checked_joint_state('joint_states', msg, joints, INPUT_RANGES['joint_states'],
                                  ('position', 'velocity'))
        effort = got.get('effort')
        return (msg.stamp_ns, [got['position'][j] for j in joints],
                [got['velocity'][j] for j in joints],
                [effort[j] for j in joints] if effort else None)

    joints = ['shoulder', 'elbow']
    messages = [(joints, [0.3, -0.2], [0.1, 0.0], [0.5, 0.1]),
                (joints, [0.3, -0.2], [0.1, 0.0], []),
                (['elbow', 'shoulder'], [0.3, -0.2], [0.1, 0.0], [0.5, 0.1]),
                (joints, [0.3, 4.0], [0.1, 0.0], [0.5, 0.1]),
                (joints, [0.3, -0.2], [math.nan, 0.0], []),
                (joints, [0.3, -0.2], [0.1, 0.0], [0.5, 1e4]),
                (joints, [0.3], [0.1, 0.0], []),
                (joints, [0.3, -0.2], [], []),
                (['shoulder', 'shoulder'], [0.3, -0.2], [0.1, 0.0], []),
                (['shoulder', 'wrist'], [0.3, -0.2], [0.1, 0.0], [])]
    outcomes = set()
    for names, position, velocity, effort in messages:
        msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 5
        raw = serialize_message(msg)
        try:
            expected = checked(raw, joints)
        except ValueError as err:
            with pytest.raises(ValueError) as got:
                joint_sample(raw, joints)
            assert str(got.value) == str(err)
            outcomes.add('refused')
            continue
        assert joint_sample(raw, joints) == expected
        outcomes.add('read')
    assert outcomes == {'read', 'refused'}
    raw = serialize_message(JointState(name=joints, position=[0.3, -0.2], velocity=[0.0, 0.0]))
    with pytest.raises(ValueError, match='stamp goes back'):
        joint_sample(raw, joints, last_stamp_ns=2 * 10**9)
