"""Pins the decoupler node over real rclpy, in-process.

It waits for measured state and then holds it; a stiffness set through the
parameter service changes the published motor angles exactly as eq. 15
predicts; out-of-range (and, with policy 'reject', infeasible) stiffness is
refused with a reason and nothing changes; NaN, wrong lengths and unknown
names are refused and the node keeps publishing; the command timeout holds;
the installed params file loads through rcl.
"""

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control import config, model
from vsa_arm_control.decoupler import Decoupler, FLAG_HOLDING, FLAG_STIFFNESS_ADJUSTED, \
    decouple
from vsa_arm_control.decoupler_node import DecouplerNode, STATUS_FIELDS
from vsa_arm_control.model import ArmParams, MOTORS
from vsa_arm_control.ros_common import joint_state
from vsa_arm_bringup.testing import RosHarness

P = ArmParams()
NODE = '/vsa_arm/decoupler'
FAST = {'max_stiffness_rate': 1000.0, 'max_position_rate': 100.0}


class Bench:
    """A decoupler fed with a fake measured state, and a probe on its outputs."""

    def __init__(self, ros, q=(0.3, -0.2), theta=(0.6, 0.4, 0.5, 0.5), overrides=None,
                 publish_state=True):
        self.ros = ros
        self.node = ros.add(DecouplerNode, namespace='/vsa_arm',
                            parameter_overrides=overrides or [])
        self.probe = ros.probe()
        self.motor = self.probe.listen('motor_setpoint', JointState)
        self.status = self.probe.listen('decoupler/status', Float64MultiArray)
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

    def publish_state(self):
        self.js.publish(joint_state(['shoulder', 'elbow'], self.q, [0.0, 0.0], [0.0, 0.0]))
        self.ms.publish(joint_state(MOTORS, self.theta, [0.0] * 4, [0.0] * 4))

    def status_row(self, joint_index):
        msg = self.status[-1]
        n = len(STATUS_FIELDS)
        return dict(zip(STATUS_FIELDS, msg.data[joint_index * n:(joint_index + 1) * n]))

    def settle(self, predicate, timeout=10.0):
        """Spin until predicate(latest motor_setpoint, status) holds on a fresh message."""
        def check():
            if not self.status or not self.motor:
                return False
            return predicate(self.motor[-1], self)
        assert self.ros.spin_until(check, timeout=timeout), 'decoupler did not settle'
        return self.motor[-1]


def expected_theta(q, stiffness):
    load = model.gravity_torques(P, q[0], q[1])
    return np.concatenate([decouple(P, q[j], stiffness[j], load[j]) for j in range(2)])


def close_to(theta_expected, tol=1e-9):
    return lambda msg, _: np.allclose(msg.position, theta_expected, atol=tol, rtol=0.0)


def overrides(values):
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def test_waits_for_state_then_holds_it(ros):
    bench = Bench(ros, publish_state=False)
    ros.spin_for(0.3)
    assert bench.motor == []            # nothing measured yet: nothing published
    bench.publish_state()
    assert ros.spin_until(lambda: bench.motor, timeout=10.0)
    first = bench.motor[0]
    assert list(first.name) == list(MOTORS)
    # The first command is the pure core's first step from the measured state:
    # the measured q at the measured stiffness (eq. 12 of the motor angles).
    core = Decoupler(P)
    k_meas = model.stiffness_from_sum(P, 1.0)
    core.reset(bench.q, [k_meas, k_meas])
    out = core.update(1.0 / 500.0, bench.q, [5.0, 5.0])
    assert_allclose(first.position, out.theta, atol=1e-12)
    assert_allclose(first.effort, out.motor_load_torque, atol=1e-12)
    for j in range(2):
        th = first.position[2 * j:2 * j + 2]
        load = model.gravity_torques(P, *bench.q)[j]
        assert model.equilibrium(P, th[0], th[1], load) == pytest.approx(bench.q[j], abs=1e-9)


def test_stiffness_parameter_changes_theta_as_eq15_predicts(ros):
    bench = Bench(ros, overrides=overrides(FAST))
    bench.settle(close_to(expected_theta(bench.q, [5.0, 5.0])))
    results = ros.set_parameters(NODE, {'shoulder.stiffness': 7.5})
    assert results[0].successful, results[0].reason
    msg = bench.settle(close_to(expected_theta(bench.q, [7.5, 5.0])))
    assert model.stiffness_from_sum(P, msg.position[0] + msg.position[1]) == \
        pytest.approx(7.5, abs=1e-9)
    assert ros.get_parameters(NODE, ['shoulder.stiffness'])['shoulder.stiffness'] == 7.5


@pytest.mark.parametrize('value', [20.0, 0.1])
def test_out_of_range_stiffness_is_refused_and_nothing_changes(ros, value):
    bench = Bench(ros, overrides=overrides(FAST))
    settled = bench.settle(close_to(expected_theta(bench.q, [5.0, 5.0])))
    result = ros.set_parameters(NODE, {'shoulder.stiffness': value})[0]
    assert not result.successful
    # rclpy's descriptor range check or our validate(): either names the field and range.
    assert 'shoulder.stiffness' in result.reason and 'range' in result.reason
    assert ros.get_parameters(NODE, ['shoulder.stiffness'])['shoulder.stiffness'] == 5.0
    ros.spin_for(0.2)
    assert_allclose(bench.motor[-1].position, settled.position, atol=1e-12)


def test_reject_policy_refuses_infeasible_stiffness_with_the_interval(ros):
    Bench(ros, q=(1.0, 0.0), overrides=overrides({**FAST, 'stiffness_policy': 'reject'}))
    result = ros.set_parameters(NODE, {'shoulder.stiffness': 2.0})[0]
    assert not result.successful
    assert 'infeasible' in result.reason and 'feasible [' in result.reason


def test_nearest_policy_raises_stiffness_and_reports_it(ros):
    bench = Bench(ros, q=(1.0, 0.0), overrides=overrides(FAST))
    assert ros.set_parameters(NODE, {'shoulder.stiffness': 2.0})[0].successful
    lo = None

    def raised(_msg, b):
        nonlocal lo
        row = b.status_row(0)
        lo = row['stiffness_min']
        return row['stiffness_requested'] == 2.0 and \
            int(row['flags']) & FLAG_STIFFNESS_ADJUSTED and \
            row['stiffness_effective'] == pytest.approx(row['stiffness_min'])
    msg = bench.settle(raised)
    assert lo > 3.3
    assert_allclose(msg.position, expected_theta(bench.q, [lo, 5.0]), atol=1e-9)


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


@pytest.mark.parametrize('bad', [
    joint_state(['shoulder'], [math.nan]),
    joint_state(['shoulder', 'elbow'], [0.1]),
    joint_state(['wrist'], [0.1]),
    joint_state(['shoulder', 'shoulder'], [0.1, 0.2]),
    joint_state([], []),
])
def test_bad_joint_setpoints_are_refused_and_the_node_keeps_running(ros, bad):
    bench = Bench(ros, overrides=overrides(FAST))
    settled = bench.settle(close_to(expected_theta(bench.q, [5.0, 5.0])))
    bench.setpoint.publish(bad)
    count = len(bench.motor)
    assert ros.spin_until(lambda: len(bench.motor) > count + 20)
    assert_allclose(bench.motor[-1].position, settled.position, atol=1e-12)
    # A good setpoint afterwards is followed.
    bench.setpoint.publish(joint_state(['elbow'], [0.25]))
    bench.settle(close_to(expected_theta([bench.q[0], 0.25], [5.0, 5.0])))


def test_joint_setpoint_moves_the_equilibrium_with_the_slew_limit(ros):
    bench = Bench(ros, overrides=overrides({'max_stiffness_rate': 1000.0,
                                            'max_position_rate': 0.5}))
    bench.setpoint.publish(joint_state(['shoulder'], [0.6]))
    bench.settle(close_to(expected_theta([0.6, bench.q[1]], [5.0, 5.0])))
    count = len(bench.motor)
    assert ros.spin_until(lambda: len(bench.motor) > count + 2 and len(bench.status) > count + 2)
    q_cmd = np.array([m.data[0] for m in bench.status])
    # Never faster than max_position_rate * dt (500 Hz).
    assert np.max(np.abs(np.diff(q_cmd))) <= 0.5 / 500.0 + 1e-12
    assert q_cmd[-1] == pytest.approx(0.6)
    # theta_dot_d: zero once there; while moving, the derivative of the published
    # theta_d, i.e. eq. 15 differentiated: (RJ/Rs)(1 + G1'(q)/K) q_dot with
    # q_dot = 0.5 rad/s and 0 < G1' < 1.66 N m/rad on this path.
    assert bench.motor[-1].velocity[0] == pytest.approx(0.0, abs=1e-9)
    # Full slew steps only: the first and last steps are partial (a setpoint
    # lands anywhere within a period, and its update advances by the time
    # elapsed), so a full step is one between two moving neighbours.
    moving = [(a, b) for a, b, c in zip(bench.motor, bench.motor[1:], bench.motor[2:])
              if a.velocity[0] > 0.9 and b.velocity[0] > 0.9 and c.velocity[0] > 0.9]
    assert len(moving) > 100
    for a, b in moving:
        assert b.velocity[0] == pytest.approx((b.position[0] - a.position[0]) * 500.0, rel=1e-9)
        assert 1.0 < b.velocity[0] < 1.0 * (1 + 1.66 / 5.0)


def test_command_timeout_holds_the_commanded_position(ros):
    bench = Bench(ros, overrides=overrides({'max_stiffness_rate': 1000.0,
                                            'max_position_rate': 0.2,
                                            'command_timeout': 0.2}))
    bench.setpoint.publish(joint_state(['shoulder'], [1.5]))

    def holding(_msg, b):
        return int(b.status_row(0)['flags']) & FLAG_HOLDING
    bench.settle(holding)
    held = bench.status_row(0)['q_command']
    ros.spin_for(0.3)
    assert bench.status_row(0)['q_command'] == pytest.approx(held, abs=1e-12)
    assert held < 1.0     # stopped on the way, did not jump to the target


def test_installed_params_file_loads_through_rcl():
    path = str(config.find_params_file())
    with RosHarness(args=['--ros-args', '--params-file', path]) as ros:
        node = ros.add(DecouplerNode, namespace='/vsa_arm')
        assert node.get_parameter('rate').value == 500.0
        assert node.get_parameter('model.spring.a').value == 48040.0
        assert node.get_parameter('shoulder.stiffness').value == 5.0
        assert node.model == ArmParams()


def test_read_only_joints_cannot_change(ros):
    ros.add(DecouplerNode, namespace='/vsa_arm')
    result = ros.set_parameters(NODE, {'joints': ['a', 'b']})[0]
    assert not result.successful
