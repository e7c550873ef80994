"""vsa_arm_bringup.client.ArmClient against the real nodes, in-process.

Pins what the CLI and harness tests do not: ``wait_until_ready`` names what is
missing (the decoupler, a plant publishing joint_states, or its messages) and
returns once they are there; positions, velocities and stiffness by joint
name; a refused stiffness comes back with the decoupler's reason and nothing
changes; a setpoint for a joint the decoupler lacks, or beyond its joint
limits (model.limits.*), is refused before it is sent, naming the limits;
Trigger services are called; on a PolledInputs node the state streams are
taken when read, never by the executor; and a script-style client with a
context of its own works against nodes spun elsewhere.
"""

import threading

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
import pytest

from vsa_arm_bringup.client import ArmClient, ArmError, status_by_joint
from vsa_arm_control.decoupler_node import DecouplerNode
from vsa_arm_control.ros_common import PolledInputs, joint_state
from vsa_arm_sim.joint_sim_node import JointSimNode

WAIT = 30.0   # s, bounds a failure only


def add_suite_half(ros):
    """The decoupler and the plant: what wait_until_ready asks for."""
    ros.add(DecouplerNode, namespace='/vsa_arm')
    ros.add(JointSimNode, namespace='/vsa_arm')


def test_wait_until_ready_names_what_is_missing(ros):
    with pytest.raises(ArmError) as missing:
        ros.client.wait_until_ready(timeout=0.5)
    assert 'missing: node /vsa_arm/decoupler; a plant publishing /vsa_arm/joint_states' \
        in str(missing.value)


def test_ready_once_decoupler_and_plant_are_up_then_state_by_joint(ros):
    add_suite_half(ros)
    arm = ros.client
    arm.wait_until_ready(timeout=WAIT)
    assert arm.missing() == []
    assert set(arm.positions()) == {'shoulder', 'elbow'}
    assert set(arm.velocities()) == {'shoulder', 'elbow'}
    assert arm.spin_until(arm.stiffness, WAIT)      # subscribed by wait_until_ready
    assert arm.spin_until(arm.decoupler_status, WAIT)['shoulder']['stiffness_requested'] == 5.0
    k = arm.stiffness()
    assert list(k) == ['shoulder', 'elbow'] and all(0.5 < v < 10.1 for v in k.values())


def test_a_refused_stiffness_returns_the_reason_and_changes_nothing(ros):
    add_suite_half(ros)
    arm = ros.client
    results = arm.set_stiffness(shoulder=20.0)
    assert len(results) == 1 and not results[0].successful
    assert 'shoulder.stiffness' in results[0].reason
    assert arm.get_parameters('decoupler', ['shoulder.stiffness']) == \
        {'shoulder.stiffness': 5.0}
    assert all(r.successful for r in arm.set_stiffness({'shoulder': 7.0}, elbow=4.0))
    assert arm.get_parameters('decoupler', ['shoulder.stiffness', 'elbow.stiffness']) == \
        {'shoulder.stiffness': 7.0, 'elbow.stiffness': 4.0}


def test_a_setpoint_for_an_unknown_joint_is_refused_before_sending(ros):
    add_suite_half(ros)
    received = ros.probe().listen('joint_setpoint', JointState)
    with pytest.raises(ArmError, match='unknown joint.*wrist.*shoulder, elbow'):
        ros.client.send_setpoint(wrist=0.1)
    with pytest.raises(ArmError, match=r'shoulder 2.5 rad outside the joint limits \[-2, 2\]'):
        ros.client.send_setpoint(shoulder=2.5, elbow=0.0)
    with pytest.raises(ArmError, match='elbow -1e.09 rad outside'):
        ros.client.send_setpoint(elbow=-1e9)
    assert ros.client.decoupler_limits() == {'shoulder': (-2.0, 2.0), 'elbow': (-2.0, 2.0)}
    with pytest.raises(ValueError, match='finite'):
        ros.client.send_setpoint(shoulder=float('nan'))
    ros.client.send_setpoint(shoulder=0.1)
    assert ros.spin_until(lambda: received, WAIT)
    assert [list(m.name) for m in received] == [['shoulder']]


def test_call_trigger_calls_the_service_and_names_a_missing_one(ros):
    ros.add(JointSimNode, namespace='/vsa_arm')
    success, _message = ros.client.call_trigger('joint_sim/reset')
    assert success is True
    with pytest.raises(ArmError, match='service /vsa_arm/no_such/reset not available'):
        ros.client.call_trigger('no_such/reset', timeout=0.5)


class PolledNode(PolledInputs, Node):
    def __init__(self, context):
        super().__init__('polled_client', namespace='/vsa_arm', context=context)


def test_streams_on_a_polled_node_are_taken_when_read(ros):
    arm = ArmClient(ros.add(PolledNode), ros.executor)
    states = arm.stream('joint_states', JointState)
    probe = ros.probe()
    pub = probe.publisher('joint_states', JointState)
    echo = probe.listen('joint_states', JointState)
    ros.wait_for_subscribers(pub, count=2)
    pub.publish(joint_state(['shoulder', 'elbow'], [0.25, -0.5]))
    assert ros.spin_until(lambda: echo, WAIT)     # delivered; the executor ran
    assert len(states) == 0                       # ... but not the polled callback
    assert arm.positions() == {'shoulder': 0.25, 'elbow': -0.5}


def test_status_by_joint_reads_the_layout_labels():
    msg = Float64MultiArray(data=[0.1, 5.0, 0.2, 4.0])
    assert status_by_joint(msg) is None
    msg.layout.dim = [MultiArrayDimension(label='joints:shoulder,elbow', size=2, stride=4),
                      MultiArrayDimension(label='q_command,stiffness_effective', size=2,
                                          stride=2)]
    assert status_by_joint(msg) == {
        'shoulder': {'q_command': 0.1, 'stiffness_effective': 5.0},
        'elbow': {'q_command': 0.2, 'stiffness_effective': 4.0}}


def test_a_script_client_with_its_own_context(ros):
    add_suite_half(ros)
    stop = threading.Event()
    spinner = threading.Thread(target=ros.spin_until, args=(stop.is_set, 120.0), daemon=True)
    spinner.start()
    try:
        with ArmClient(domain_id=ros.domain_id, timeout=WAIT) as arm:
            assert arm.context.get_domain_id() == ros.domain_id
            assert arm.node.get_name().startswith('_vsa_arm_client_')
            arm.wait_until_ready()
            assert all(r.successful for r in arm.set_stiffness(shoulder=6.0))
            assert arm.decoupler_joints() == ['shoulder', 'elbow']
    finally:
        stop.set()
        spinner.join(timeout=WAIT)
    assert not spinner.is_alive()
