"""Pins the drive_sim ROS node: its schema, the truth it publishes, faults by parameter.

In-process on a virtual bus: the node declares DRIVE_SIM_SCHEMA, publishes the
plant's truth on ~/joint_states and ~/motor_states (the initial pose, spring
torques balanced), refuses a bad fault parameter with a reason, and
fault.drive_fault puts that drive (only) in fault with the given error code.
"""

import uuid

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from vsa_arm_hw import cia402 as ds
from vsa_arm_sim.drive_sim_node import DriveSimNode
from vsa_arm_sim.drive_sim_params import DRIVE_SIM_SCHEMA, drive_sim_config


def test_schema_defaults_make_a_config():
    config = drive_sim_config(DRIVE_SIM_SCHEMA.defaults())
    assert [w.node_id for w in config.wiring] == [1, 2, 3, 4]
    bad = dict(DRIVE_SIM_SCHEMA.defaults(), **{'shoulder_m2.node_id': 1})
    with pytest.raises(ValueError, match='distinct'):
        drive_sim_config(bad)


def test_truth_and_fault_injection(ros):
    overrides = [Parameter('bus.interface', value='virtual'),
                 Parameter('bus.channel', value=f'drive_sim_node_{uuid.uuid4().hex}'),
                 Parameter('initial.motor_positions', value=[0.3, 0.3, 0.2, 0.2])]
    node = ros.add(DriveSimNode, namespace='/vsa_arm', parameter_overrides=overrides)
    probe = ros.probe()
    joints = probe.listen('drive_sim/joint_states', JointState, keep=5)
    motors = probe.listen('drive_sim/motor_states', JointState, keep=5)
    assert ros.spin_until(lambda: joints and motors, timeout=20.0)
    assert list(joints[-1].name) == ['shoulder', 'elbow']
    assert list(motors[-1].position) == pytest.approx([0.3, 0.3, 0.2, 0.2], abs=0.05)
    assert abs(joints[-1].effort[0]) < 0.05          # equal pretension: balanced spring torque
    result = ros.set_parameters('/vsa_arm/drive_sim', {'fault.open_winding': ['wrist_m1']})
    assert not result[0].successful and 'wrist_m1' in result[0].reason
    result = ros.set_parameters('/vsa_arm/drive_sim', {'fault.drive_fault_code': 0x4310,
                                                       'fault.drive_fault': 'elbow_m1'})
    assert all(r.successful for r in result), [r.reason for r in result]
    states = node.sim.snapshot()[3]
    assert states[2] is ds.State.FAULT or states[2] is ds.State.FAULT_REACTION_ACTIVE
    assert [s for i, s in enumerate(states) if i != 2] == [ds.State.SWITCH_ON_DISABLED] * 3
    assert node.sim.drives[2].model.error_code == 0x4310
