"""The estimator (vsa_arm_control.estimator, estimator_node) against the simulator's truth.

Pins: on the plant with its motors held, the stiffness from the tensions and
from the motor angles is within 2 % of the plant's actual K whenever both
tendons of the joint are taut, the spring torque from the tensions is the
plant's tau_E, and the external torque estimate is within 5 % of a step of
external torque in steady state, with tau_E from the tensions or from
joint_states.effort; a sample that does not advance changes nothing, a long
gap restarts the observer. In the running suite (SuiteHarness, the estimator
is one of its nodes) estimated/stiffness is within 2 % of joint_stiffness and
estimated/external_torque within 5 % of the external_torque the simulator
applies, once at rest; bad input is refused naming the field. The node's quick
input check (inputs.checked_in_order) agrees with inputs.checked_joint_state.
The node reports on /diagnostics like every node: idle (OK, saying so) with no
subscriber, and at its update rate once one of its outputs has one.
"""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Float64MultiArray

from vsa_arm_control import model
from vsa_arm_control.estimator import Estimator
from vsa_arm_control.estimator_node import EstimatorNode
from vsa_arm_control.model import ArmParams
from vsa_arm_control.ros_common import float_array
from vsa_arm_bringup.testing import SuiteHarness
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, initial_state

P = ArmParams()
DT = 1e-3


def hold_pose(q, k):
    """Motor angles of eq. 15 holding q [rad] at K [N m/rad] against gravity."""
    load = model.gravity_torques(P, q[0], q[1])
    theta = []
    for j in range(2):
        total = model.sum_from_stiffness(P, k[j])
        diff = 2 * P.actuator.joint_pulley_radius / P.actuator.motor_pulley_radius \
            * (q[j] + load[j] / k[j])
        theta += [(total + diff) / 2, (total - diff) / 2]
    return theta


def run(estimator, seconds, external, q=(0.6, -0.4), k=(6.0, 3.0), every=4, start=(0.0, 0.0)):
    """The plant with PD-held motors; the estimator fed every ``every`` steps (250 Hz)."""
    plant = ArmPlant(P)
    theta = hold_pose(q, k)
    sim = Simulation(plant, DT, 1, initial_state(start, theta))
    rs = P.actuator.motor_pulley_radius
    rows = []
    for n in range(int(round(seconds / DT))):
        x = sim.x
        out = plant.outputs(x)
        if n % every == 0:
            estimator.tensions, estimator.motor_angles = out.tension, x[4:8]
            e = estimator.update(n * DT, x[0:2], x[2:4], out.joint_torque)
            taut = [min(model.tendon_stretch(P.actuator, x[j], x[4 + 2 * j], x[5 + 2 * j])) > 0.0
                    for j in range(2)]
            rows.append((n * DT, e, out, taut))
        u = tuple(rs * out.tension[i] + 150.0 * (theta[i] - x[4 + i]) - 6.0 * x[8 + i]
                  for i in range(4))
        sim.step(u + tuple(external(n * DT)))
    return rows


@pytest.mark.parametrize('source', ['tensions', 'joint_states'])
def test_estimates_match_the_plant(source):
    tau = (0.3, -0.15)
    rows = run(Estimator(P, source, 50.0), 1.5,
               lambda t: tau if t >= 1.0 else (0.4 * math.sin(7 * t), 0.0))
    taut = 0
    for t, e, out, both in rows:
        assert e.spring_torque == pytest.approx(out.joint_torque, abs=1e-9)
        for j in range(2):
            if both[j]:
                taut += 1
                assert e.stiffness_tensions[j] == pytest.approx(out.stiffness[j], rel=0.02)
                assert e.stiffness_motor_angles[j] == pytest.approx(out.stiffness[j], rel=0.02)
    assert taut > 500
    steady = [e.external_torque for t, e, _, _ in rows if t >= 1.3]
    np.testing.assert_allclose(steady, [tau] * len(steady), rtol=0.05)


def test_a_sample_that_does_not_advance_changes_nothing_and_a_gap_restarts():
    est = Estimator(P)
    est.tensions = (10.0, 10.0, 8.0, 8.0)
    assert est.update(1.0, (0.1, 0.0), (0.0, 0.0)).external_torque == (0.0, 0.0)
    first = est.update(1.004, (0.1, 0.0), (0.0, 0.0)).external_torque
    assert first != (0.0, 0.0)                          # the tensions do not hold gravity
    assert est.update(1.004, (0.1, 0.0), (0.0, 0.0)) is None
    assert est.update(1.0, (0.1, 0.0), (0.0, 0.0)) is None
    assert est.update(2.0, (0.1, 0.0), (0.0, 0.0)).external_torque == (0.0, 0.0)   # restarted
    with pytest.raises(ValueError, match='source'):
        Estimator(P, 'guess')
    nothing = Estimator(P).update(0.0, (0.0, 0.0), (0.0, 0.0))
    assert nothing == (None, None, None, None)          # no tensions, no motor angles yet


def test_in_the_suite_estimates_match_the_simulator():
    external = (0.4, 0.2)          # below the collision thresholds: no reflex
    with SuiteHarness() as arm:
        probe = arm.probe(name='estimates')
        got = {t: probe.listen(t, Float64MultiArray, keep=50) for t in (
            'estimated/stiffness', 'estimated/external_torque', 'estimated/spring_torque')}
        assert all(r.successful for r in arm.set_stiffness(shoulder=6.0, elbow=4.0))
        arm.send_setpoint(shoulder=0.5, elbow=0.3)
        assert arm.wait_until_at({'shoulder': 0.5, 'elbow': 0.3}, stiffness=(6.0, 4.0))
        pub = probe.publisher('external_torque', Float64MultiArray)
        arm.wait_for_subscribers(pub)
        pub.publish(float_array(external))
        assert arm.wait_until_at({'shoulder': 0.5, 'elbow': 0.3}, hold=1.0, timeout=30.0)

        def close():
            k_true, k_est = arm.stiffness(), got['estimated/stiffness']
            r = got['estimated/external_torque']
            if not (k_true and k_est and r):
                return False
            k_est = list(k_est[-1].data)
            return all(abs(k_est[i] - k_true[i % 2]) <= 0.02 * k_true[i % 2] for i in range(4)) \
                and all(abs(a - b) <= 0.05 * abs(b) for a, b in zip(r[-1].data, external))
        assert arm.spin_until(close, 20.0), (arm.stiffness(), got['estimated/stiffness'][-1:],
                                             got['estimated/external_torque'][-1:])
        labels = [d.label for d in got['estimated/stiffness'][-1].layout.dim]
        assert labels == ['source:tensions,motor_angles', 'joints:shoulder,elbow']
        estimator = arm.suite_nodes['estimator']
        assert estimator.rejections.total() == 0
        bad = probe.publisher('spring_tension', Float64MultiArray)
        arm.wait_for_subscribers(bad)

        def refused():       # polled, keep last 1: the simulator's messages overwrite ours
            bad.publish(float_array([1.0, -5.0, 3.0, 4.0]))
            return 'spring_tension' in estimator.rejections.last
        assert arm.spin_until(refused, 10.0)
        assert 'spring_tension.data' in estimator.rejections.last['spring_tension']


@pytest.mark.parametrize('names, position, velocity, effort', [
    (('shoulder', 'elbow'), (0.1, 0.2), (0.3, 0.4), ()),
    (('shoulder', 'elbow'), (0.1, 0.2), (0.3, 0.4), (1.0, -1.0)),
    (('elbow', 'shoulder'), (0.1, 0.2), (0.3, 0.4), ()),             # another order
    (('shoulder', 'elbow'), (0.1, math.nan), (0.3, 0.4), ()),
    (('shoulder', 'elbow'), (0.1, 0.2), (math.inf, 0.4), ()),
    (('shoulder', 'elbow'), (0.1, 3.2), (0.3, 0.4), ()),             # beyond pi
    (('shoulder', 'elbow'), (0.1, 0.2), (), ()),                     # velocity required
    (('shoulder', 'elbow'), (0.1, 0.2), (0.3, 0.4), (1.0,)),
    (('shoulder', 'elbow'), (0.1, 0.2), (0.3, 0.4), (1.0, 1001.0)),
    (('shoulder',), (0.1,), (0.3,), ()),
    (('shoulder', 'shoulder'), (0.1, 0.2), (0.3, 0.4), ()),
])
def test_the_quick_input_check_agrees_with_checked_joint_state(names, position, velocity,
                                                               effort):
    from vsa_arm_control.estimator import INPUT_RANGES
    from vsa_arm_control.inputs import checked_in_order
    from vsa_arm_control.inputs import checked_joint_state
    from vsa_arm_control.wire import JointStateData
    msg = JointStateData(1, 2, '', names, position, velocity, effort)
    args = ('joint_states', msg, model.JOINTS, INPUT_RANGES['joint_states'],
            ('position', 'velocity'))
    try:
        slow = checked_joint_state(*args)
    except ValueError as exc:
        with pytest.raises(ValueError) as refused:
            checked_in_order(*args)
        assert str(refused.value) == str(exc)
    else:
        expected = {f: tuple(slow[f][j] for j in model.JOINTS) if f in slow else None
                    for f in ('position', 'velocity', 'effort')}
        assert {f: tuple(v) if v is not None else None
                for f, v in checked_in_order(*args).items()} == expected


def test_the_node_reports_idle_then_its_update_rate_on_diagnostics(ros):
    node = ros.add(EstimatorNode, namespace='/vsa_arm')
    probe = ros.probe()
    probe.listen('/diagnostics', DiagnosticArray)
    name = node.get_fully_qualified_name()

    def latest():
        found = probe.statuses(name)
        return (found[-1], {kv.key: kv.value for kv in found[-1].values}) if found else None
    assert ros.spin_until(latest, timeout=10.0)
    status, values = latest()
    assert status.level == DiagnosticStatus.OK and status.message.startswith('idle')
    assert values['active'] == 'false' and values['pid']
    probe.listen('estimated/stiffness', Float64MultiArray)      # a subscriber: it wakes

    def running():
        got = latest()
        return got and got[1]['active'] == 'true' and got[1]['cycles'] not in ('0', '1')
    assert ros.spin_until(running, timeout=15.0)
    status, values = latest()
    assert status.level <= DiagnosticStatus.WARN, status.message   # WARN: missed, if loaded
    assert float(values['rate_nominal_hz']) == 250.0
    assert {'joint_states_age_s', 'motor_states_age_s', 'spring_tension_age_s'} <= set(values)
