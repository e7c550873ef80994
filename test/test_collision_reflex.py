"""The collision reflex in the decoupler (collision.CollisionReflex, Decoupler, the node).

Pins: the reflex takes each sample once, restarts its observer after a gap;
soften uses the softest feasible stiffness while in force and gives the
stiffness back at the rate limit after re-arming (no jump); hold freezes the
reference at the measured position at once; halt also refuses setpoints and
re-arms only on request; a new collision config re-arms. On the headless arm:
the paper's collision experiment (fig. 14: K_d 4 and 8 N m/rad, start 30 and
60 deg, forearm vertical, tip driven onto a stiff sensor) is detected <= 10
ms after contact; the first strike's peak is the same with and without the
reflex (it is over before any reflex acts), every strike from 50 ms after
contact on (what the reflex can reach through the springs) is lower with
soften and with retract, and retract leaves the sensor (no force pressing
on); no false alarm over the paper's tracking scenarios (figs. 6-11,
vsa_arm_bringup.reflex_check, quick runs) nor over the control targets' steps,
sine and 0.5 kg tip load, while each push is detected and the arm is back at
rest, re-armed, after it. In the suite: a
push is reported on decoupler/collision, halt refuses setpoints naming the
reason, decoupler/rearm re-arms and setpoints are followed again.
"""

import math

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from vsa_arm_control.collision import CollisionConfig, CollisionReflex
from vsa_arm_control.decoupler import FLAG_COLLISION, Decoupler, DecouplerConfig
from vsa_arm_control.model import ArmParams
from vsa_arm_control.ros_common import float_array
from vsa_arm_bringup import reflex_check
from vsa_arm_bringup.testing import SuiteHarness
from vsa_arm_sim import collision_experiment as ce
from vsa_arm_sim.headless import HeadlessArm

P = ArmParams()


def test_samples_are_taken_once_and_a_gap_restarts_the_observer():
    reflex = CollisionReflex(P, CollisionConfig(debounce=0.0))
    q, dq = (0.3, 0.1), (0.0, 0.0)
    reflex.update(1.0, q, dq, (0.0, 0.0))          # the springs hold nothing: "external"
    r = reflex.update(1.002, q, dq, (0.0, 0.0))
    assert r is None and reflex.external_torque[0] != 0.0
    before = reflex.external_torque
    assert reflex.update(1.002, q, dq, (5.0, 5.0)) is None    # same stamp: same sample
    assert reflex.external_torque == before
    reflex.update(2.0, q, dq, (0.0, 0.0))                      # 1 s gap: restarted
    assert reflex.external_torque == (0.0, 0.0)


def collided(reaction, **config):
    reflex = CollisionReflex(P, CollisionConfig(threshold=(1.0, 1.0), debounce=0.0,
                                                reaction=reaction, **config))
    q = (0.0, 0.0)
    reflex.update(0.0, q, (0.0, 0.0), (0.0, 0.0))
    t = 0.0
    while not reflex.collided:                 # the springs push 3 N m nobody explains
        t += 0.002
        reflex.update(t, q, (0.0, 0.0), (3.0, 0.0))
    return reflex, t


def test_soften_gives_the_stiffness_back_at_the_rate_limit():
    reflex, t = collided('soften', release_time=0.0)
    assert reflex.events[0][0] == 'collision' and reflex.events[0][1].joint == 'shoulder'
    assert reflex.stiffness(0, 8.0, 2.0, 10.0, 0.002) == 2.0
    assert reflex.stiffness(1, 5.0, 1.5, 10.0, 0.002) == 1.5
    assert 're-armed' in reflex.rearm(t)
    assert reflex.events[-1][:2] == ('rearmed', 'on request')
    ks = [reflex.stiffness(0, 8.0, 2.0, 10.0, 0.1) for _ in range(8)]
    assert ks[:5] == pytest.approx([3.0, 4.0, 5.0, 6.0, 7.0]) and ks[6:] == [8.0, 8.0]
    assert reflex.rearm(t) == 'already armed'


def test_halt_refuses_setpoints_until_rearmed_and_never_releases_itself():
    reflex, t = collided('halt', release_time=0.1)
    for n in range(200):                                   # quiet for 0.4 s
        reflex.update(t + 0.002 * (n + 1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert reflex.halted
    reflex.rearm(t + 1.0)
    assert not reflex.halted and not reflex.collided


def test_hold_freezes_the_reference_and_halt_refuses_setpoints_in_the_decoupler():
    for reaction in ('hold', 'halt'):
        config = DecouplerConfig(collision=CollisionConfig(threshold=(1.0, 1.0), debounce=0.0,
                                                           reaction=reaction))
        dec = Decoupler(P, config)
        dec.start(0.0, (0.0, 0.0), (0.8, 0.8, 0.8, 0.8))
        dec.set_joint_setpoint(0.0, (1.0, 0.0))
        t, q = 0.0, [0.0, 0.0]
        status = None
        while not dec.collision.collided:
            t += 0.002
            q[0] += 0.001                               # the arm lags far behind
            _, status, _ = dec.update(t, q, (0.5, 0.0), (-3.0, 0.0))
        _, status, _ = dec.update(t + 0.002, q, (0.5, 0.0), (-3.0, 0.0))
        assert status[0].q_command == pytest.approx(q[0], abs=1e-9)    # frozen at q
        assert int(status[0].flags) & FLAG_COLLISION
        refused = dec.setpoint_rejection({'shoulder': 0.2}, ('shoulder', 'elbow'))
        assert (refused is not None) == (reaction == 'halt')
        dec.rearm(t + 0.01)
        assert dec.setpoint_rejection({'shoulder': 0.2}, ('shoulder', 'elbow')) is None
    dec.configure(DecouplerConfig(collision=CollisionConfig(reaction='none')))
    assert dec.collision.config.reaction == 'none' and not dec.collision.collided


def test_retract_plans_the_reference_back_along_the_push_and_softens():
    config = DecouplerConfig(collision=CollisionConfig(threshold=(1.0, 1.0), debounce=0.0,
                                                       reaction='retract', release_time=0.0))
    dec = Decoupler(P, config)
    dec.start(0.0, (0.0, 0.0), (0.8, 0.8, 0.8, 0.8))
    dec.set_joint_setpoint(0.0, (1.0, 0.0))
    t, q = 0.0, [0.0, 0.0]
    # the springs pull down (-3 N m) yet the arm moves up: pushed up, tau_ext > 0
    while not dec.collision.collided:
        t += 0.002
        q[0] += 0.001
        dec.update(t, q, (0.5, 0.0), (-3.0, 0.0))
    at_event = q[0]
    for _ in range(1000):                       # 2 s: the retreat is planned and done
        t += 0.002
        _, status, _ = dec.update(t, q, (0.0, 0.0), (0.0, 0.0))
    assert dec.collision.monitor.event.torque > 0.0
    assert status[0].q_command == pytest.approx(at_event + config.collision.retract_distance,
                                                abs=1e-6)
    assert status[1].q_command == pytest.approx(0.0, abs=1e-9)     # not pushed: holds
    assert dec.collision.in_force == 'retract'


@pytest.mark.parametrize('stiffness', ce.STIFFNESS)
@pytest.mark.parametrize('start', ce.STARTS_DEG)
def test_fig14_collision_is_detected_within_10_ms_and_the_reflex_lowers_the_push(stiffness,
                                                                                 start):
    without, soft, back = (ce.run(stiffness, start, r) for r in ('none', 'soften', 'retract'))
    print(f'\nK {stiffness:g} N m/rad, start {start:g} deg: contact at {soft.contact_time:.3f} s,'
          f' detected {1e3 * soft.detection_delay:.0f} ms after; first strike '
          f'{without.first_peak:.0f} N / {1e3 * without.first_duration:.0f} ms; from '
          f'{1e3 * ce.REFLEX_REACH_S:.0f} ms on: peak {without.reach_peak:.0f} -> '
          f'{soft.reach_peak:.0f} / {back.reach_peak:.0f} N, pressing {without.pressing:.1f} -> '
          f'{soft.pressing:.1f} / {back.pressing:.1f} N (none -> soften / retract)')
    for impact in (without, soft, back):
        assert impact.event_joint == 'shoulder'
        assert 0.0 <= impact.detection_delay <= 0.010
        assert 0.003 <= impact.first_duration <= 0.010            # the paper: ~6 ms
    for reflex in (soft, back):                                   # before any reflex acts:
        assert reflex.first_peak == pytest.approx(without.first_peak, rel=1e-6)
        assert reflex.reach_peak < 0.9 * without.reach_peak
    assert soft.pressing < 0.5 * without.pressing
    assert back.pressing < 0.05 * without.pressing                # it left the sensor


def test_in_the_suite_a_push_is_reported_and_halt_holds_until_rearmed():
    with SuiteHarness(overrides={'decoupler': {'collision.reaction': 'halt'}}) as arm:
        probe = arm.probe(name='collision_probe')
        events = probe.listen('decoupler/collision', DiagnosticStatus)
        decoupler = arm.suite_nodes['decoupler']
        arm.send_setpoint(shoulder=0.4, elbow=0.0)
        assert arm.wait_until_at({'shoulder': 0.4, 'elbow': 0.0}, timeout=30.0)
        push = probe.publisher('external_torque', Float64MultiArray)
        arm.wait_for_subscribers(push)
        push.publish(float_array([-4.0, 0.0]))
        assert arm.spin_until(lambda: events, 10.0)
        values = {kv.key: kv.value for kv in events[0].values}
        assert events[0].level == DiagnosticStatus.WARN
        assert values['joint'] == 'shoulder' and values['reaction'] == 'halt'
        assert float(values['torque_nm']) < -1.0
        push.publish(float_array([0.0, 0.0]))
        arm.send_setpoint(shoulder=0.6)                       # refused while halted
        assert arm.spin_until(lambda: 'halted' in decoupler.rejections.last.get(
            'joint_setpoint', ''), 10.0)
        client = probe.create_client(Trigger, '/vsa_arm/decoupler/rearm')
        assert arm.spin_until(client.service_is_ready, 10.0)
        future = client.call_async(Trigger.Request())
        assert arm.spin_until(future.done, 10.0) and future.result().success
        assert arm.spin_until(lambda: any(e.level == DiagnosticStatus.OK for e in events), 10.0)
        arm.send_setpoint(shoulder=0.6)
        assert arm.wait_until_at({'shoulder': 0.6}, timeout=30.0)
        assert not math.isnan(decoupler.core.collision.external_torque[0])


def test_headless_arm_runs_the_reflex_only_when_asked():
    arm = HeadlessArm()
    arm.external = (3.0, 0.0)
    arm.run(0.3)
    assert not arm.decoupler.collision.collided
    arm = HeadlessArm(collision=True)
    arm.external = (3.0, 0.0)
    arm.run(0.3)
    assert arm.decoupler.collision.collided


def test_no_false_alarm_over_the_tracking_scenarios():
    """The scenarios of figs. 6-11 (quick runs: every scenario, both waveforms), reflex on."""
    rows = reflex_check.scenario_rows(quick=True)
    assert len(rows) == 8
    assert [r.what for r in rows if r.events] == [], reflex_check.table(rows)
    threshold = CollisionConfig().threshold
    assert all(p < 0.5 * thr for r in rows for p, thr in zip(r.peak, threshold)), \
        reflex_check.table(rows)


def test_control_targets_hold_with_the_reflex_on():
    """Steps and the tip load raise no alarm; a push is an external torque and may be
    detected: soften, then re-armed by itself, the arm back at rest at its setpoint."""
    rows = reflex_check.control_target_rows(sine_k=(4.0,), push_k=(4.0,))
    assert [r.what for r in rows if not r.ok] == [], reflex_check.table(rows)
    quiet = [r for r in rows if not r.what.startswith('push')]
    assert [r.what for r in quiet if r.events] == [], reflex_check.table(rows)
    assert all(r.events for r in rows if r.what.startswith('push')), reflex_check.table(rows)
