"""The joint_sim node, spun in-process (vsa_arm_sim.joint_sim_node).

Pins: every simulation step publishes joint_states, motor_states, joint_stiffness,
spring_tension (and /clock), stamped exactly 1/step_rate apart, the first at one period
(never 0, "unstamped"); in lockstep, constant motor torques, an external torque and a
payload reproduce the offline plant run to rounding, and joint_sim/status reports the
payload; commands merge by motor name, saturate, and time out to zero torque after
motor_command_timeout; a command must answer one of the plant's recent motor states (its
stamp), else it is refused and counted per motor with a warning naming the motor; a
motor_command is judged as inputs.checked_joint_state judges it (names a subset of the
motors, finite efforts); external_torque deflects the joint; bad input (non-finite, out
of range, wrong names or lengths) and malformed bytes on every subscription are refused
with a warning naming the topic while the last good input stays and the node keeps
stepping; a diverging plant stops, reports ``fault`` and publishes the held state until
~/reset; ~/reset restores the initial state; a command answering a state older than
motor_command_timeout is ignored with a warning; /diagnostics carries the step rate, the
command ages and the fault; runtime parameters are validated (bad values rejected with a
reason); contact_force appears when the contact is enabled; a stalled lockstep sim
republishes its unchanged state; the installed params file's joint_sim section is
exactly the schema's defaults.
"""

import math

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from vsa_arm_control import config
from vsa_arm_control.inputs import checked_joint_state
from vsa_arm_control.model import ArmParams, MOTORS
from vsa_arm_control.rates import LOOP_RATE_HZ, SIM_SUBSTEPS
from vsa_arm_control.ros_common import float_array, joint_state
from vsa_arm_control.wire import JointStateData
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.joint_sim_node import COMMAND_FIELDS, STATUS_FIELDS, JointSimNode, \
    motor_efforts
from vsa_arm_sim.plant import ArmPlant, initial_state
from vsa_arm_sim.sim_core import JOINT_SIM_SCHEMA

# A serialized message whose header claims a sequence longer than the bytes
MALFORMED = b'\x00\x03\x00\x00' + b'\xff' * 40

FQN = '/vsa_arm/joint_sim'
PERIOD_NS = round(1e9 / LOOP_RATE_HZ)
THETA0 = [0.7, 0.75, 0.6, 0.65]
Q0 = [0.2, -0.1]


def start(ros, **params):
    values = {'initial.joint_positions': Q0, 'initial.motor_positions': THETA0, **params}
    overrides = [Parameter(k, value=v) for k, v in values.items()]
    return ros.add(JointSimNode, namespace='/vsa_arm', parameter_overrides=overrides)


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def listen_all(probe):
    topics = {'joint_states': JointState, 'motor_states': JointState,
              'joint_stiffness': Float64MultiArray, 'spring_tension': Float64MultiArray,
              'contact_force': Float64MultiArray, 'joint_sim/status': Float64MultiArray}
    return {t: probe.listen(t, m, depth=1000) for t, m in topics.items()}


def latest_state_stamp(probe, ros):
    """The stamp of the newest motor_states (probe listening): a command must answer a
    recent state of the plant (command authority)."""
    assert ros.spin_until(lambda: probe.latest('motor_states'), 10.0)
    return probe.latest('motor_states').header.stamp


def command(probe, ros, values):
    pub = probe.publisher('motor_command', JointState)
    ros.wait_for_subscribers(pub)
    pub.publish(joint_state(list(values), effort=list(values.values()),
                            stamp=latest_state_stamp(probe, ros)))


def test_publishes_every_output_every_step(ros):
    start(ros, publish_clock=True)
    probe = ros.probe()
    got = listen_all(probe)
    clock = probe.listen('/clock', Clock, depth=1000)
    assert ros.spin_until(lambda: len(got['joint_states']) >= 60 and len(clock) >= 60, 20.0)
    stamps = [stamp_ns(m) for m in got['joint_states']]
    assert set(np.diff(stamps)) == {PERIOD_NS}       # one message per step, none skipped
    assert stamps[0] > 0 and stamps[0] % PERIOD_NS == 0
    assert [m.name for m in got['motor_states'][:1]] == [list(MOTORS)]
    assert list(got['joint_states'][0].name) == ['shoulder', 'elbow']
    for topic in ('motor_states', 'joint_stiffness', 'spring_tension'):
        assert len(got[topic]) >= 50, topic
    assert len(got['spring_tension'][-1].data) == 4 and len(got['joint_stiffness'][-1].data) == 2
    assert got['contact_force'] == []                # contact disabled
    assert all(math.isfinite(v) for v in got['joint_states'][-1].position)


def test_lockstep_matches_offline_plant(ros):
    """Four 'drives' answer each motor_states with one command each; 200 steps."""
    last = 201 * PERIOD_NS             # the initial state is at one period
    torques = {'shoulder_m1': 0.9, 'shoulder_m2': 0.4, 'elbow_m1': -0.3, 'elbow_m2': 7.5}
    external = (0.05, -0.02)
    sim_node = start(ros, lockstep=True, substeps=2)
    probe = ros.probe()
    got = listen_all(probe)
    pubs = {m: probe.create_publisher(JointState, 'motor_command', 10) for m in MOTORS}
    payload = (0.3, 0.5)
    ext_pub = probe.publisher('external_torque', Float64MultiArray)
    payload_pub = probe.publisher('payload', Float64MultiArray)
    ros.wait_for_subscribers(ext_pub)
    ros.wait_for_subscribers(payload_pub)
    ext_pub.publish(float_array(external))
    payload_pub.publish(float_array(payload))
    assert ros.spin_until(lambda: sim_node.core.external == external
                          and sim_node.core.sim.plant.payload == payload, 10.0)
    answered = set()

    def answer(msg):
        stamp = stamp_ns(msg)
        if stamp in answered or stamp >= last:   # a repeat, or done
            return
        answered.add(stamp)
        for m, pub in pubs.items():
            pub.publish(joint_state([m], effort=[torques[m]], stamp=msg.header.stamp))

    for pub in pubs.values():       # matched before the first answer, or it is lost
        ros.wait_for_subscribers(pub)
    probe.create_subscription(JointState, 'motor_states', answer, 100)

    def done():
        return got['joint_states'] and stamp_ns(got['joint_states'][-1]) == last

    assert ros.spin_until(done, 60.0), (len(answered), sim_node.core.steps)
    # The diagnostics go out only once the sim has seen their subscription (its
    # matched event), so early steps may lack them: take ones sent after step 200
    # (the stalled sim republishes its final state).
    counts = {t: len(got[t]) for t in ('spring_tension', 'joint_stiffness', 'joint_sim/status')}
    assert ros.spin_until(lambda: all(len(got[t]) > n for t, n in counts.items()), 10.0)
    assert stamp_ns(got['motor_states'][-1]) == last

    offline = Simulation(ArmPlant(ArmParams(), payload=payload), 1.0 / LOOP_RATE_HZ, 2,
                         initial_state(Q0, THETA0))
    x = offline.run(tuple(torques[m] for m in MOTORS) + external, 200)
    joints, motors = got['joint_states'][-1], got['motor_states'][-1]
    np.testing.assert_allclose(joints.position, x[0:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(joints.velocity, x[2:4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(motors.position, x[4:8], rtol=0, atol=1e-12)
    np.testing.assert_allclose(motors.velocity, x[8:12], rtol=0, atol=1e-12)
    assert list(motors.effort) == [0.9, 0.4, -0.3, 6.0]      # elbow_m2 saturated
    out = offline.plant.outputs(x)
    np.testing.assert_allclose(joints.effort, out.joint_torque, atol=1e-9)
    np.testing.assert_allclose(got['spring_tension'][-1].data, out.tension, atol=1e-9)
    np.testing.assert_allclose(got['joint_stiffness'][-1].data, out.stiffness, atol=1e-12)
    status = got['joint_sim/status'][-1]
    assert status.layout.dim[0].label == ','.join(STATUS_FIELDS)
    assert list(status.data) == [*payload, *out.stop_torque, 0.0]


def test_commands_merge_saturate_and_time_out(ros):
    start(ros, motor_command_timeout=0.05)
    probe = ros.probe()
    got = listen_all(probe)
    command(probe, ros, {'shoulder_m1': 1.5})
    command(probe, ros, {'elbow_m2': -50.0})

    def effort():
        m = probe.latest('motor_states')
        return list(m.effort) if m else None

    assert ros.spin_until(lambda: effort() == [1.5, 0.0, 0.0, -6.0], 10.0)
    # no fresh command: after motor_command_timeout both drop to zero torque
    assert ros.spin_until(lambda: effort() == [0.0, 0.0, 0.0, 0.0], 10.0)
    assert got['motor_states']


def rosout(probe):
    qos = QoSProfile(depth=1000, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    logs = []
    probe.create_subscription(Log, '/rosout', lambda m: logs.append(m), qos)
    return logs


def test_bad_input_is_refused_and_last_good_stays(ros):
    start(ros, motor_command_timeout=30.0)
    probe = ros.probe()
    listen_all(probe)
    pub = probe.publisher('motor_command', JointState)
    ros.wait_for_subscribers(pub)
    stamp = latest_state_stamp(probe, ros)
    pub.publish(joint_state(['shoulder_m1'], effort=[1.0], stamp=stamp))
    bad = [joint_state(['shoulder_m1'], effort=[math.nan]),
           joint_state(['shoulder_m1'], effort=[1e308]),
           joint_state(['shoulder_m1'], effort=[2.0, 3.0]),
           joint_state(['wrist_m1'], effort=[2.0]),
           joint_state(['shoulder_m1', 'shoulder_m1'], effort=[2.0, 2.0])]
    for msg in bad:
        pub.publish(msg)
    ext = probe.publisher('external_torque', Float64MultiArray)
    payload = probe.publisher('payload', Float64MultiArray)
    ros.wait_for_subscribers(ext)
    ros.wait_for_subscribers(payload)
    for msg in ([1.0], [math.inf, 0.0], [1e308, 0.0]):
        ext.publish(float_array(msg))
    for msg in ([1.0], [-0.1, 0.0], [0.0, 1e308], [math.nan, 0.0]):
        payload.publish(float_array(msg))
    pub.publish(joint_state(['elbow_m2'], effort=[0.5],      # in order after the bad ones
                            stamp=latest_state_stamp(probe, ros)))
    assert ros.spin_until(lambda: probe.latest('motor_states')
                          and list(probe.latest('motor_states').effort) == [1.0, 0.0, 0.0, 0.5],
                          10.0)
    node = ros.nodes[0]
    assert node.core.external == (0.0, 0.0) and node.core.sim.plant.payload == (0.0, 0.0)


def test_motor_efforts_take_what_the_full_check_takes():
    """The one-motor shortcut of motor_efforts accepts and refuses what
    inputs.checked_joint_state does, with its reasons."""
    def data(names, effort, position=()):
        return JointStateData(1, 2, '', tuple(names), tuple(position), (), tuple(effort))
    cases = [data(['shoulder_m1'], [1.5]), data(['elbow_m2'], [-1e308]),
             data(['elbow_m1'], [0.5], position=[1.0, 2.0]),
             data(['shoulder_m1', 'elbow_m2'], [1.0, 2.0]),
             data(['shoulder_m1'], [math.nan]), data(['shoulder_m1'], [-math.inf]),
             data(['wrist_m1'], [1.0]), data(['shoulder_m1'], []),
             data(['shoulder_m1'], [1.0, 2.0]), data([], []),
             data(['shoulder_m1', 'shoulder_m1'], [1.0, 1.0])]
    for msg in cases:
        try:
            expected = checked_joint_state('motor_command', msg, MOTORS, COMMAND_FIELDS,
                                           ('effort',), subset=True)['effort']
        except ValueError as err:
            with pytest.raises(ValueError) as got:
                motor_efforts(msg)
            assert str(got.value) == str(err)
        else:
            assert motor_efforts(msg) == expected


@pytest.mark.parametrize('lockstep', [False, True], ids=['free-running', 'lockstep'])
def test_malformed_bytes_on_every_input_are_dropped_and_the_node_steps_on(ros, lockstep):
    node = start(ros, lockstep=lockstep)
    probe = ros.probe()
    logs = rosout(probe)
    got = listen_all(probe)
    pubs = {topic: probe.publisher(topic, kind) for topic, kind in (
        ('motor_command', JointState), ('external_torque', Float64MultiArray),
        ('payload', Float64MultiArray))}
    for pub in pubs.values():
        ros.wait_for_subscribers(pub)
    for pub in pubs.values():
        pub.publish(MALFORMED)            # rclpy publishes bytes as a serialized message
    pubs['payload'].publish(float_array([0.2, 0.0]))   # a good one after the bad ones

    def warned(topic):
        return any(m.name.endswith('joint_sim') and m.msg.startswith(f'{topic} rejected')
                   and 'malformed' in m.msg for m in logs)

    assert ros.spin_until(lambda: node.core.sim.plant.payload == (0.2, 0.0), 10.0)
    assert ros.spin_until(lambda: all(warned(t) for t in pubs), 10.0), \
        [m.msg for m in logs]
    if lockstep:      # a full set of commands after the malformed one: one step
        pubs['motor_command'].publish(joint_state(list(MOTORS), effort=[0.1] * 4,
                                                  stamp=latest_state_stamp(probe, ros)))
        assert ros.spin_until(lambda: got['joint_states']
                              and stamp_ns(got['joint_states'][-1]) == 2 * PERIOD_NS, 10.0)
    else:
        n = len(got['joint_states'])
        assert ros.spin_until(lambda: len(got['joint_states']) > n + 20, 10.0)  # still stepping
    assert node.fault == ''


def test_divergence_stops_the_plant_until_reset(ros):
    """A floor far too stiff for the step: the plant stops, reports, holds; ~/reset restarts."""
    node = start(ros, **{'initial.joint_positions': [0.5, 0.0], 'contact.enabled': True,
                         'contact.height': -0.3, 'contact.stiffness': 1e9})
    probe = ros.probe()
    logs = rosout(probe)
    got = listen_all(probe)
    probe.listen('/diagnostics', DiagnosticArray)
    assert ros.spin_until(lambda: node.fault, 10.0)
    assert 'plant stopped' in node.fault
    assert ros.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR and
                                      s.message.startswith('plant stopped')
                                      for s in probe.statuses(FQN)), 10.0)
    n = len(got['joint_states'])
    assert ros.spin_until(lambda: len(got['joint_states']) > n + 10, 10.0)   # still publishing
    for msg in list(got['joint_states'])[-5:]:
        assert list(msg.position) == pytest.approx([0.5, 0.0]) and list(msg.velocity) == [0, 0]
    assert list(got['motor_states'][-1].velocity) == [0.0] * 4
    assert ros.spin_until(lambda: any(m.msg == node.fault and m.level == Log.ERROR
                                      for m in logs), 10.0)
    assert ros.spin_until(lambda: got['joint_sim/status'], 10.0)
    assert got['joint_sim/status'][-1].data[-1] == 1.0
    # a softer floor, then ~/reset: running again
    assert ros.set_parameters(FQN, {'contact.stiffness': 1e4})[0].successful
    assert node.fault                       # a parameter change does not restart it
    client = probe.create_client(Trigger, f'{FQN}/reset')
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done, 10.0) and future.result().success
    assert node.fault == ''
    assert ros.spin_until(lambda: abs(probe.latest('joint_states').velocity[0]) > 1e-6, 10.0)


def test_external_torque_deflects_joint(ros):
    """Gravity off, motors stiff and heavy: q settles near q0 + tau_ext / K (eq. 14)."""
    start(ros, **{'model.gravity': 0.0, 'model.actuator.gear_ratio': 1e8,
                  'model.upper_arm.damping': 0.5, 'model.forearm.damping': 0.5,
                  'initial.joint_positions': [0.0, 0.0],
                  'initial.motor_positions': [0.8, 0.8, 0.8, 0.8]})
    probe = ros.probe()
    listen_all(probe)
    pub = probe.publisher('external_torque', Float64MultiArray)
    ros.wait_for_subscribers(pub)
    pub.publish(float_array([0.5, -0.2]))
    k = 2 * 48040.0 * 0.02 * 0.04 ** 2 * 1.6 + 2 * 157.4 * 0.04 ** 2
    target = (0.5 / k, -0.2 / k)

    def near():
        m = probe.latest('joint_states')
        return m and all(abs(q - t) < 0.02 * abs(t) for q, t in zip(m.position, target))

    assert ros.spin_until(near, 30.0)


def test_reset_restores_initial_state(ros):
    start(ros)
    probe = ros.probe()
    listen_all(probe)
    command(probe, ros, {'shoulder_m1': 3.0, 'shoulder_m2': -3.0})
    assert ros.spin_until(lambda: probe.latest('joint_states')
                          and abs(probe.latest('joint_states').position[0] - Q0[0]) > 0.01, 10.0)
    client = probe.create_client(Trigger, f'{FQN}/reset')
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done, 10.0)
    assert future.result().success
    first = len(probe.messages['joint_states'])
    assert ros.spin_until(lambda: len(probe.messages['joint_states']) > first + 1, 10.0)
    # the first state after the reset is the initial one (commands were cleared too)
    after = probe.messages['joint_states'][first]
    np.testing.assert_allclose(after.position, Q0, atol=1e-3)


def test_runtime_parameters_are_validated(ros):
    start(ros)
    probe = ros.probe()
    got = listen_all(probe)
    bad = [('substeps', 0), ('motor_command_timeout', -1.0), ('contact.stiffness', -5.0),
           ('initial.joint_positions', [0.0]),
           ('initial.motor_positions', [0.0, math.nan, 0.0, 0.0]),
           ('end_stops.stiffness', [1e4, 0.0]), ('max_payload', -1.0),
           ('end_stops.stiffness', [1e5, 1e3]),           # too stiff for 1 ms steps
           ('max_motor_effort', 5.0),                     # below the 6 N m motor limit
           ('initial.joint_positions', [2.5, 0.0])]       # beyond the end stop
    for name, value in bad:
        result = ros.set_parameters(FQN, {name: value})[0]
        assert not result.successful, name
        assert name in result.reason or 'range' in result.reason, result.reason
    assert ros.get_parameters(FQN, ['substeps'])['substeps'] == SIM_SUBSTEPS
    read_only = ros.set_parameters(FQN, {'step_rate': 1000.0})[0]
    assert not read_only.successful
    ok = ros.set_parameters(FQN, {'substeps': 4, 'contact.enabled': True,
                                  'contact.height': -0.3})
    assert all(r.successful for r in ok)
    assert ros.spin_until(lambda: got['contact_force'], 10.0)
    fx, fy = got['contact_force'][-1].data
    assert fx == 0.0 and fy >= 0.0


def test_lockstep_republishes_when_stalled(ros):
    start(ros, lockstep=True, lockstep_republish_period=0.05)
    probe = ros.probe()
    got = listen_all(probe)
    assert ros.spin_until(lambda: len(got['motor_states']) >= 3, 10.0)
    assert {stamp_ns(m) for m in got['motor_states']} == {PERIOD_NS}   # no command, no step
    # an incomplete set of commands does not step either
    command(probe, ros, {'shoulder_m1': 1.0, 'shoulder_m2': 1.0, 'elbow_m1': 1.0})
    n = len(got['motor_states'])
    assert ros.spin_until(lambda: len(got['motor_states']) >= n + 2, 10.0)
    assert {stamp_ns(m) for m in got['motor_states']} == {PERIOD_NS}
    command(probe, ros, {'elbow_m2': 1.0})
    assert ros.spin_until(lambda: stamp_ns(got['motor_states'][-1]) == 2 * PERIOD_NS, 10.0)


def test_installed_params_file_section_is_the_schema_defaults():
    with open(config.find_params_file()) as f:
        section = yaml.safe_load(f)['/vsa_arm/joint_sim']['ros__parameters']

    def flat(tree, prefix=''):
        for key, value in tree.items():
            if isinstance(value, dict):
                yield from flat(value, f'{prefix}{key}.')
            else:
                yield prefix + key, value
    assert dict(flat(section)) == JOINT_SIM_SCHEMA.defaults()


@pytest.mark.parametrize('name', ['joint_sim'])
def test_node_name(ros, name):
    node = start(ros)
    assert node.get_name() == name and node.get_namespace() == '/vsa_arm'


def test_a_command_answering_no_recent_state_is_refused_and_counted(ros):
    """Command authority: unstamped, old or invented stamps are refused, per motor."""
    node = start(ros, motor_command_timeout=30.0)
    probe = ros.probe()
    logs = rosout(probe)
    listen_all(probe)
    pub = probe.publisher('motor_command', JointState)
    ros.wait_for_subscribers(pub)
    pub.publish(joint_state(['shoulder_m2'], effort=[1.0]))               # unstamped
    stamp = latest_state_stamp(probe, ros)
    pub.publish(joint_state(['shoulder_m2'], effort=[1.0],
                            stamp=stamp.__class__(sec=stamp.sec + 100)))   # invented
    assert ros.spin_until(lambda: node.core.authority.refused['shoulder_m2'] == 2, 10.0)
    assert ros.spin_until(lambda: any('motor_command rejected' in m.msg and 'shoulder_m2' in m.msg
                                      and 'answers none' in m.msg for m in logs), 10.0)
    assert node.rejections.counts['motor_command'] == 2
    assert list(probe.latest('motor_states').effort) == [0.0] * 4           # none applied
    pub.publish(joint_state(['shoulder_m2'], effort=[1.0], stamp=latest_state_stamp(probe, ros)))
    assert ros.spin_until(lambda: list(probe.latest('motor_states').effort)[1] == 1.0, 10.0)
    assert node.core.authority.refused == {'shoulder_m1': 0, 'shoulder_m2': 2, 'elbow_m1': 0,
                                           'elbow_m2': 0}


def test_a_command_answering_an_old_state_is_ignored_and_ages_are_diagnosed(ros):
    node = start(ros, motor_command_timeout=0.2)          # 100 states at 500 Hz
    probe = ros.probe()
    logs = rosout(probe)
    got = listen_all(probe)
    probe.listen('/diagnostics', DiagnosticArray)
    pub = probe.publisher('motor_command', JointState)
    ros.wait_for_subscribers(pub)
    assert ros.spin_until(lambda: len(got['motor_states']) > 200, 20.0)
    assert ros.spin_until(lambda: any(s.level == DiagnosticStatus.WARN and 'waiting for '
                                      'shoulder_m1' in s.message for s in probe.statuses(FQN)))
    old = got['motor_states'][-160].header.stamp                # 160 states ago: stale
    pub.publish(joint_state(['shoulder_m1'], effort=[2.0], stamp=old))
    assert ros.spin_until(lambda: any('answers none' in m.msg for m in logs))
    assert node.core.applied[0] == 0.0
    fresh = got['motor_states'][-1].header.stamp                # the newest we have
    pub.publish(joint_state(['shoulder_m1'], effort=[2.0], stamp=fresh))
    assert ros.spin_until(lambda: list(probe.latest('motor_states').effort)[0] == 2.0)
    # no further command: after 0.2 s of simulated time it is stale, and named
    errors = ros.spin_until(lambda: [s for s in probe.statuses(FQN)
                                     if s.level == DiagnosticStatus.ERROR], 20.0)
    assert errors and 'shoulder_m1 stale' in errors[-1].message
    values = {kv.key: kv.value for kv in errors[-1].values}
    assert float(values['rate_nominal_hz']) == LOOP_RATE_HZ
    assert float(values['shoulder_m1_age_s']) > 0.2 and values['shoulder_m2_age_s'] == ''
    assert 'shoulder_m1' in values['stale_inputs'].split(',')
    assert float(values['real_time_factor']) > 0.0 and values['fault'] == ''
    assert list(probe.latest('motor_states').effort)[0] == 0.0
