"""The bad-input matrix on the hardware bridge's command input (docs/faults.md).

The suite on simulated drives (test/hw_suite.py, position mode: decoupler ->
motor_setpoint -> hardware_bridge -> CiA 402 drives) holding the arm at POSE;
a probe publishes on motor_setpoint, besides the decoupler, each defect
{NaN, +inf, -inf, above and below the position limits, wrong length, empty,
unknown names, duplicate names, malformed bytes, another type's bytes} again
and again until the bridge has refused it naming the topic and the problem.
Each case asserts: the bridge still active and not tripped, the drives refused
no frame, the simulated truth within 0.01 rad of POSE. In effort mode: a
motor_command not answering the bridge's states is refused (command authority).
"""

import math
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from hw_suite import HardwareSuite
from vsa_arm_control.model import MOTORS
from vsa_arm_control.ros_common import float_array, joint_state

POSE = {'shoulder': 0.4, 'elbow': 0.2}
STIFFNESS = (5.0, 5.0)
POSE_TOL = 0.01
MALFORMED = b'\x00\x03\x00\x00' + b'\xff' * 40
GOOD = [0.73] * 4


def _setpoint(names, positions):
    return joint_state(list(names), list(positions))


# kind -> (message or bytes, a token the refusal reason contains)
CASES = {
    'nan': (_setpoint(MOTORS, [math.nan] * 4), 'motor_setpoint.position: non-finite'),
    '+inf': (_setpoint(MOTORS, [math.inf] * 4), 'motor_setpoint.position: non-finite'),
    '-inf': (_setpoint(MOTORS, [-math.inf] * 4), 'motor_setpoint.position: non-finite'),
    'above range': (_setpoint(MOTORS, [1e9] * 4), 'motor_setpoint position'),
    'below range': (_setpoint(MOTORS, [-1e9] * 4), 'motor_setpoint position'),
    'wrong length': (_setpoint(MOTORS, GOOD[:3]), 'motor_setpoint.position: 3 values'),
    'empty': (JointState(), 'motor_setpoint name: no motor named'),
    'unknown names': (_setpoint([f'wrist_{i}' for i in range(4)], GOOD), 'unknown names'),
    'duplicate names': (_setpoint([MOTORS[0]] * 4, GOOD), 'repeated names'),
    'malformed bytes': (MALFORMED, 'malformed'),
    'wrong type': (serialize_message(float_array([1.0, 2.0])), 'JointState:'),
}


def truth_deviation(arm):
    q = arm._q(arm.truth)
    return max(abs(q[j] - POSE[j]) for j in POSE)


@pytest.fixture(scope='module')
def bridge_arm():
    with HardwareSuite(command_mode='position', pretensioned=True) as arm:
        assert arm.wait_active(), f'bridge not active: {arm.lifecycle_state()}'
        assert all(r.successful for r in arm.set_stiffness(shoulder=STIFFNESS[0],
                                                           elbow=STIFFNESS[1]))
        arm.send_setpoint(**POSE)
        assert arm.wait_until_at(POSE, stiffness=STIFFNESS, timeout=40.0)
        arm.bad = arm.watch.publisher('motor_setpoint', JointState)
        arm.wait_for_subscribers(arm.bad)
        yield arm


@pytest.mark.parametrize('kind', list(CASES))
def test_a_bad_motor_setpoint_is_refused_by_the_bridge_and_the_pose_holds(bridge_arm, kind):
    arm = bridge_arm
    message, token = CASES[kind]
    rejections = arm.bridge.rejections
    before = rejections.counts.get('motor_setpoint', 0)

    def refused():
        arm.bad.publish(message)
        return rejections.counts.get('motor_setpoint', 0) > before and \
            token in rejections.last.get('motor_setpoint', '')
    assert arm.spin_until(refused, 10.0), rejections.last.get('motor_setpoint')
    arm.spin_for(0.05)
    assert arm.lifecycle_state() == 'active'
    assert arm.bridge.bus.core.trip is None
    assert arm.drive_sim.sim.rejected == []
    assert truth_deviation(arm) <= POSE_TOL, arm._q(arm.truth)


def test_the_docs_state_the_bridge_case_count():
    text = (Path(__file__).resolve().parents[1] / 'docs' / 'faults.md').read_text()
    assert f'{len(CASES)} bridge cases' in text
