"""Estimation from measurements (vsa_arm_control.estimation) against the plant's truth.

Pins: eq. 1 inverted (the spring slope from a tension) equals model.spring_slope
on the taut branch and the slack ramp; in a simulated run the stiffness from
the tensions and from the motor angles (eq. 12) equals the plant's actual K
while both tendons are taut (far inside the 2 % asked), and the spring torque
from the tensions equals eq. 8; the rigid-body terms equal model.mass_matrix,
model.gravity_torques and the plant's Coriolis terms; the momentum observer
reads 0 without external torque, follows a step of external torque with time
constant 1/K_O to within 5 % in steady state, sees an unmodelled payload as
its gravity torque and nothing once told about it; reset and bad arguments.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from vsa_arm_control import model
from vsa_arm_control.estimation import MomentumObserver, RigidBody, spring_slope, \
    spring_torques, stiffness_from_motor_angles, stiffness_from_tensions
from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, initial_state

P = ArmParams()
DT = 1e-3


@pytest.mark.parametrize('stretch', [-0.02, -0.01, -1e-4, 0.0, 1e-4, 0.01, 0.05, 0.2])
def test_spring_slope_inverts_eq1(stretch):
    tension = model.spring_force(P.spring, stretch)
    assert spring_slope(P.spring, tension) == pytest.approx(
        model.spring_slope(P.spring, stretch), rel=1e-9)


def hold_pose(params, q, stiffness):
    """Motor angles of eq. 15 holding q [rad] at K [N m/rad] against gravity."""
    load = model.gravity_torques(params, q[0], q[1])
    theta = []
    for j in range(2):
        total = model.sum_from_stiffness(params, stiffness[j])
        diff = 2 * params.actuator.joint_pulley_radius / params.actuator.motor_pulley_radius \
            * (q[j] + load[j] / stiffness[j])
        theta += [(total + diff) / 2, (total - diff) / 2]
    return theta


def run(plant, x0, theta_d, seconds, external=lambda t: (0.0, 0.0), each=None):
    """PD-held motors (as the PIDs would), external torque as a function of time."""
    sim = Simulation(plant, DT, 1, x0)
    x = sim.x
    rs = plant.params.actuator.motor_pulley_radius
    for n in range(int(round(seconds / DT))):
        t = n * DT
        load = [rs * f for f in plant.outputs(x).tension]
        u = tuple(load[i] + 150.0 * (theta_d[i] - x[4 + i]) - 6.0 * x[8 + i] for i in range(4))
        x = sim.step(u + tuple(external(t)))
        if each is not None:
            each(t + DT, x)
    return x


def test_stiffness_and_spring_torque_from_measurements_in_a_run():
    plant = ArmPlant(P)
    q, k = (0.6, -0.4), (6.0, 3.0)
    theta = hold_pose(P, q, k)
    seen = {'taut': 0}

    def check(t, x):
        out = plant.outputs(x)
        assert spring_torques(P, out.tension) == pytest.approx(out.joint_torque, abs=1e-12)
        k_tension = stiffness_from_tensions(P, out.tension)
        k_angles = stiffness_from_motor_angles(P, x[4:8])
        k_exact = stiffness_from_motor_angles(P, x[4:8], q=x[0:2])
        for j in range(2):
            assert k_exact[j] == pytest.approx(out.stiffness[j], rel=1e-12)
            if min(model.tendon_stretch(P.actuator, x[j], x[4 + 2 * j], x[5 + 2 * j])) >= 0.0:
                seen['taut'] += 1
                assert k_tension[j] == pytest.approx(out.stiffness[j], rel=1e-9)
                assert k_angles[j] == pytest.approx(out.stiffness[j], rel=1e-12)

    # from hanging at rest to the pose: swings through taut and slack states
    run(plant, initial_state((0.0, 0.0), theta), theta, 2.0,
        external=lambda t: (0.4 * math.sin(7 * t), -0.2 * math.cos(5 * t)), each=check)
    assert seen['taut'] > 3000


def test_slack_tendon_stiffness_from_tensions_is_the_actual_slope():
    plant = ArmPlant(P)
    x = initial_state((0.3, 0.0), (0.2, 0.2, 0.5, 0.5))       # shoulder m1 slack
    out = plant.outputs(x)
    assert 0.0 < out.tension[0] < P.spring.c
    assert stiffness_from_tensions(P, out.tension)[0] == pytest.approx(out.stiffness[0], rel=1e-9)
    # eq. 12 assumes both taut and is off by far here
    k_eq12 = stiffness_from_motor_angles(P, x[4:8])[0]
    assert abs(k_eq12 - out.stiffness[0]) > 0.2 * out.stiffness[0]


@pytest.mark.parametrize('payload', [(0.0, 0.0), (0.3, 0.6)])
def test_rigid_body_terms(payload):
    body = RigidBody(P, payload)
    plant = ArmPlant(P, payload=payload)
    q, dq = (0.7, -1.1), (1.3, -0.6)
    if payload == (0.0, 0.0):
        np.testing.assert_allclose(body.mass_matrix(q[1]), model.mass_matrix(P, q[1]), rtol=1e-13)
        np.testing.assert_allclose(body.gravity(q), model.gravity_torques(P, *q), rtol=1e-13)
    # M q'' = tau - C q' - G with C q' + C^T q' = M' q'; check the plant's q'' against it
    x = initial_state(q, (0.6, 0.6, 0.6, 0.6), dq)
    dx = plant.derivatives(0.0, x, (0.0,) * 6)
    m = np.array(body.mass_matrix(q[1]))
    eps = 1e-7
    m_dot = (np.array(body.mass_matrix(q[1] + eps * dq[1]))
             - np.array(body.mass_matrix(q[1] - eps * dq[1]))) / (2 * eps)
    tau = np.array(plant.outputs(x).joint_torque) - np.array(body.damping) * np.array(dq)
    c_dq = m_dot @ np.array(dq) - np.array(body.coriolis_transpose_term(q, dq))
    np.testing.assert_allclose(m @ np.array(dx[2:4]), tau - c_dq - np.array(body.gravity(q)),
                               rtol=1e-7, atol=1e-9)


def observe(plant, observer, seconds, external, q=(0.6, -0.4), k=(6.0, 3.0)):
    theta = hold_pose(plant.params, q, k)
    x0 = initial_state(q, theta)
    history = []

    def each(t, x):
        tau_e = spring_torques(plant.params, plant.outputs(x).tension)
        history.append((t, observer.update(x[0:2], x[2:4], tau_e, DT)))

    observer.update(x0[0:2], x0[2:4], spring_torques(plant.params, plant.outputs(x0).tension), DT)
    x = run(plant, x0, theta, seconds, external, each)
    observe.final_state = x
    return np.array([h[0] for h in history]), np.array([h[1] for h in history])


@pytest.mark.parametrize('gain', [20.0, 50.0, 100.0])
def test_observer_follows_a_step_of_external_torque(gain):
    step_time, tau = 0.3, (0.3, -0.15)
    t, r = observe(ArmPlant(P), MomentumObserver(P, gain), 0.3 + 10.0 / gain,
                   lambda t: tau if t >= step_time else (0.0, 0.0))
    before = t < step_time
    assert np.abs(r[before]).max() < 1e-3                       # nothing to see before
    for j in range(2):
        np.testing.assert_allclose(r[-50:, j], tau[j], rtol=0.05)   # steady state, 5 %
        assert abs(r[-1, j] - tau[j]) < 1e-3 * abs(tau[j])          # (in fact far better)
        # first-order response: 63 % of the step after one time constant 1/K_O
        crossed = t[(~before) & (r[:, j] / tau[j] >= 1.0 - math.exp(-1.0))][0]
        assert crossed - step_time == pytest.approx(1.0 / gain, rel=0.1, abs=1.5 * DT)


def test_observer_sees_an_unmodelled_payload_as_its_gravity_torque():
    """At rest (joints damped so that the arm settles, 1 and 0.5 N m s/rad)."""
    p = replace(P, upper_arm=replace(P.upper_arm, damping=1.0),
                forearm=replace(P.forearm, damping=0.5))
    payload = (0.0, 0.3)
    plant = ArmPlant(p, payload=payload)
    unaware = MomentumObserver(p, 50.0)
    pose = dict(q=(0.6, 0.5), k=(8.0, 6.0))
    _, r = observe(plant, unaware, 3.0, lambda t: (0.0, 0.0), **pose)
    q = observe.final_state[0:2]
    assert np.abs(observe.final_state[2:4]).max() < 1e-3
    aware = MomentumObserver(p, 50.0, payload=payload)
    _, r_aware = observe(plant, aware, 3.0, lambda t: (0.0, 0.0), **pose)
    # the springs hold the payload: to a model without it, that torque is "external"
    g_extra = np.array(RigidBody(p, payload).gravity(q)) - np.array(RigidBody(p).gravity(q))
    assert np.abs(g_extra).min() > 0.1
    np.testing.assert_allclose(r[-1], -g_extra, rtol=0.01)
    assert np.abs(r_aware[-100:]).max() < 0.01 * np.abs(g_extra).min()


def test_reset_and_bad_arguments():
    obs = MomentumObserver(P, (30.0, 60.0))
    assert obs.gain == (30.0, 60.0)
    obs.update((0.1, 0.2), (0.0, 0.0), (0.0, 0.0), DT)
    r = obs.update((0.1, 0.2), (0.0, 0.0), (0.5, 0.5), DT)
    assert r != (0.0, 0.0)
    obs.reset()
    assert obs.residual == (0.0, 0.0)
    assert obs.update((0.1, 0.2), (0.0, 0.0), (0.5, 0.5), DT) == (0.0, 0.0)   # new p0
    with pytest.raises(ValueError, match='dt'):
        obs.update((0.1, 0.2), (0.0, 0.0), (0.5, 0.5), 0.0)
    for bad in (0.0, -1.0, math.nan, (1.0, 2.0, 3.0)):
        with pytest.raises(ValueError, match='gain'):
            MomentumObserver(P, bad)
    with pytest.raises(ValueError, match='tensions'):
        stiffness_from_tensions(P, (1.0, 2.0))
    with pytest.raises(ValueError, match='thetas'):
        stiffness_from_motor_angles(P, (1.0, 2.0))
