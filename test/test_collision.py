"""Collision detection and reaction (vsa_arm_control.collision).

Pins: an event needs the torque above the threshold for the whole debounce
time (a shorter spike is ignored) and comes once per collision, naming the
joint with the largest excess, its torque and the detection time; re-arming
needs every joint below the release threshold (hysteresis) for the release
time, or a request (release_time 0: request only); each reaction turns the
commands into what it promises (soften: the softest feasible K, hold: the
measured position of the event, halt: the halt flag, none: unchanged) until
re-armed; bad configs and inputs are refused. End to end on the plant with
the momentum observer: a step of external torque is detected at the time
the first-order observer predicts, and the tip striking a floor is detected
within a few ms of the contact, with no false alarm while the arm swings.
"""

import math

import numpy as np
import pytest

from vsa_arm_control import model
from vsa_arm_control.collision import ARMED, COLLIDED, CollisionConfig, CollisionMonitor
from vsa_arm_control.estimation import MomentumObserver, spring_torques
from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, ContactParams, initial_state

DT = 1e-3
P = ArmParams()


def feed(monitor, samples, t0=0.0, q=(0.1, 0.2)):
    """Feed (torque pairs) at 1 ms; return [(t, event)] of the events."""
    events = []
    for n, tau in enumerate(samples):
        t = t0 + n * DT
        event = monitor.update(t, tau, q)
        if event is not None:
            events.append((t, event))
    return events


def test_debounce_ignores_a_short_spike_and_fires_after_the_debounce_time():
    monitor = CollisionMonitor(CollisionConfig(threshold=(1.0, 1.0), debounce=0.005))
    spike = [(0.0, 0.0)] * 10 + [(1.5, 0.0)] * 5 + [(0.0, 0.0)] * 10   # 4 ms above: ignored
    assert feed(monitor, spike) == [] and monitor.state == ARMED
    hit = [(0.0, 0.0)] * 10 + [(-1.5, 0.2)] * 20
    events = feed(monitor, hit, t0=1.0)
    assert len(events) == 1                                   # once per collision
    t, event = events[0]
    assert t == pytest.approx(1.0 + 0.010 + 0.005)
    assert (event.joint, event.index, event.torque, event.time) == ('shoulder', 0, -1.5, t)
    assert event.reaction == 'soften' and monitor.state == COLLIDED and monitor.event == event


def test_the_joint_with_the_largest_excess_is_named():
    monitor = CollisionMonitor(CollisionConfig(threshold=(2.0, 0.5), debounce=0.0))
    (_, event), = feed(monitor, [(3.0, -1.0)])     # 1.5 x vs 2 x the threshold
    assert event.joint == 'elbow' and event.torque == -1.0


def test_rearm_needs_release_threshold_for_release_time():
    config = CollisionConfig(threshold=(1.0, 1.0), release_threshold=(0.4, 0.4), debounce=0.0,
                             release_time=0.1)
    monitor = CollisionMonitor(config)
    assert len(feed(monitor, [(1.2, 0.0)])) == 1
    # between release and trigger threshold: stays collided, no new event
    assert feed(monitor, [(0.7, 0.0)] * 300, t0=0.001) == [] and monitor.state == COLLIDED
    # below release, but interrupted before 0.1 s
    feed(monitor, [(0.1, 0.1)] * 50 + [(0.0, 0.5)] + [(0.1, 0.1)] * 60, t0=0.4)
    assert monitor.state == COLLIDED
    feed(monitor, [(0.1, 0.1)] * 101, t0=0.6)
    assert monitor.state == ARMED and monitor.reaction.kind == 'none'
    assert len(feed(monitor, [(0.0, 1.1)], t0=0.8)) == 1     # a new collision, a new event


def test_release_time_zero_rearms_on_request_only():
    monitor = CollisionMonitor(CollisionConfig(debounce=0.0, release_time=0.0, reaction='halt'))
    feed(monitor, [(5.0, 0.0)])
    feed(monitor, [(0.0, 0.0)] * 2000, t0=0.001)
    assert monitor.state == COLLIDED and monitor.apply((0.1, 0.2), (5.0, 5.0), (1.0, 1.0))[2]
    monitor.rearm()
    assert monitor.state == ARMED
    assert monitor.apply((0.1, 0.2), (5.0, 5.0), (1.0, 1.0)) == ((0.1, 0.2), (5.0, 5.0), False)


@pytest.mark.parametrize('reaction, expected', [
    ('none', ((0.5, -0.2), (6.0, 4.0), False)),
    ('soften', ((0.5, -0.2), (3.3, 1.2), False)),
    ('hold', ((0.31, 0.07), (6.0, 4.0), False)),
    ('halt', ((0.5, -0.2), (6.0, 4.0), True)),
])
def test_reactions_turn_into_commands_until_rearmed(reaction, expected):
    monitor = CollisionMonitor(CollisionConfig(threshold=(1.0, 0.5), debounce=0.0,
                                               reaction=reaction))
    commands = ((0.5, -0.2), (6.0, 4.0), (3.3, 1.2))
    assert monitor.apply(*commands) == ((0.5, -0.2), (6.0, 4.0), False)     # armed: unchanged
    (_, event), = feed(monitor, [(0.0, 0.0), (0.0, 2.0)], q=(0.31, 0.07))
    assert event.reaction == reaction == monitor.reaction.kind
    feed(monitor, [(0.0, 2.0)], t0=0.01, q=(0.4, 0.2))     # the arm moves on: hold stays put
    assert monitor.apply(*commands) == expected
    monitor.rearm()
    assert monitor.apply(*commands) == ((0.5, -0.2), (6.0, 4.0), False)


def test_retract_softens_and_backs_the_pushed_joints_off_along_the_push():
    monitor = CollisionMonitor(CollisionConfig(threshold=(1.0, 0.5), debounce=0.0,
                                               reaction='retract', retract_distance=0.1))
    commands = ((0.5, -0.2), (6.0, 4.0), (3.3, 1.2))
    # the elbow pushed negative (beyond half its threshold), the shoulder not at all
    feed(monitor, [(0.0, 0.0), (0.2, -2.0)], q=(0.31, 0.07))
    q, k, halt = monitor.apply(*commands)
    assert q == pytest.approx((0.31, 0.07 - 0.1)) and k == (3.3, 1.2) and not halt
    with pytest.raises(ValueError, match='q: the measured joint angles'):
        CollisionMonitor(monitor.config).update(0.0, (5.0, 0.0))


def test_clock_restart_restarts_the_timers():
    monitor = CollisionMonitor(CollisionConfig(threshold=(1.0, 1.0), debounce=0.005))
    feed(monitor, [(2.0, 0.0)] * 4, t0=10.0)
    assert feed(monitor, [(2.0, 0.0)] * 4, t0=0.0) == []     # 8 samples above, timers restarted
    assert len(feed(monitor, [(2.0, 0.0)] * 3, t0=0.004)) == 1


@pytest.mark.parametrize('config, field', [
    (CollisionConfig(threshold=(1.0,)), 'threshold'),
    (CollisionConfig(threshold=(1.0, -1.0)), 'threshold'),
    (CollisionConfig(threshold=(1.0, math.nan)), 'threshold'),
    (CollisionConfig(release_threshold=(3.0, 0.1)), 'release_threshold'),   # above threshold
    (CollisionConfig(debounce=-0.001), 'debounce'),
    (CollisionConfig(release_time=math.inf), 'release_time'),
    (CollisionConfig(reaction='explode'), 'reaction'),
    (CollisionConfig(retract_distance=0.0), 'retract_distance'),
])
def test_bad_configs_are_refused(config, field):
    with pytest.raises(ValueError, match=field):
        CollisionMonitor(config)


def test_bad_inputs_are_refused():
    monitor = CollisionMonitor(CollisionConfig(debounce=0.0, reaction='hold'))
    with pytest.raises(ValueError, match='external_torque'):
        monitor.update(0.0, (math.nan, 0.0))
    with pytest.raises(ValueError, match='external_torque'):
        monitor.update(0.0, (1.0,))
    with pytest.raises(ValueError, match='q'):
        monitor.update(0.0, (5.0, 0.0))      # hold needs the measured position


# --- end to end: plant -> momentum observer -> monitor -------------------------

def held_pose(q, k):
    load = model.gravity_torques(P, q[0], q[1])
    theta = []
    for j in range(2):
        total = model.sum_from_stiffness(P, k[j])
        diff = 2 * P.actuator.joint_pulley_radius / P.actuator.motor_pulley_radius \
            * (q[j] + load[j] / k[j])
        theta += [(total + diff) / 2, (total - diff) / 2]
    return theta


def closed_loop(plant, x0, theta_d, seconds, monitor, observer, external=lambda t: (0.0, 0.0)):
    """PD-held motors; returns the events [(t, event)] and the tip heights."""
    sim = Simulation(plant, DT, 1, x0)
    x = sim.x
    rs = P.actuator.motor_pulley_radius
    events, heights = [], []
    out = plant.outputs(x)
    observer.update(x[0:2], x[2:4], spring_torques(P, out.tension), DT)
    for n in range(int(round(seconds / DT))):
        u = tuple(rs * out.tension[i] + 150.0 * (theta_d[i] - x[4 + i]) - 6.0 * x[8 + i]
                  for i in range(4))
        x = sim.step(u + tuple(external(n * DT)))
        t = (n + 1) * DT
        out = plant.outputs(x)
        r = observer.update(x[0:2], x[2:4], spring_torques(P, out.tension), DT)
        event = monitor.update(t, r, x[0:2])
        if event is not None:
            events.append((t, event))
        heights.append((t, out.tip_position[1]))
    return events, heights


def test_a_step_of_external_torque_is_detected_when_the_observer_predicts():
    gain, tau, threshold, debounce, t_step = 50.0, 2.0, 1.0, 0.005, 0.3
    plant = ArmPlant(P)
    q, k = (0.6, 0.3), (6.0, 4.0)
    theta = held_pose(q, k)
    monitor = CollisionMonitor(CollisionConfig(threshold=(threshold, threshold),
                                               debounce=debounce))
    events, _ = closed_loop(plant, initial_state(q, theta), theta, 0.5, monitor,
                            MomentumObserver(P, gain),
                            external=lambda t: (tau, 0.0) if t >= t_step else (0.0, 0.0))
    (t, event), = events
    # r = tau (1 - exp(-K_O t)) crosses the threshold at -ln(1 - thr/tau) / K_O
    expected = t_step + DT - math.log(1.0 - threshold / tau) / gain + debounce
    assert event.joint == 'shoulder' and event.torque > threshold
    assert t == pytest.approx(expected, abs=2.5 * DT)


def test_the_tip_striking_a_floor_is_detected_without_false_alarms():
    floor = ContactParams(enabled=True, height=-0.45, stiffness=2e4, damping=1e4)
    plant = ArmPlant(P, floor)
    start, target, k = (1.4, -0.6), (0.3, 0.0), (6.0, 4.0)    # the target is below the floor
    theta = held_pose(target, k)
    monitor = CollisionMonitor(CollisionConfig(threshold=(0.5, 0.3), debounce=0.003,
                                               reaction='hold'))
    events, heights = closed_loop(plant, initial_state(start, theta), theta, 1.0, monitor,
                                  MomentumObserver(P, 100.0))
    heights = np.array(heights)
    touch = heights[heights[:, 1] < floor.height][0, 0]        # first sample in contact
    assert touch > 0.05                                         # it swung first
    assert len(events) == 1
    t, event = events[0]
    assert touch <= t <= touch + 0.015
    assert monitor.reaction.kind == 'hold' and monitor.reaction.hold_position is not None
