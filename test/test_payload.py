"""A tip payload on the plant (point masses at the elbow and the forearm tip).

Pins: a payload is the same arm as one whose links carry the masses (mass,
centre of mass and inertia combined by the parallel-axis theorem), so M(q),
C(q, q') and G(q) change together; the power balance holds with it; with the
motors held, the static deflection under a payload is the analytic gravity
torque / K (eq. 14) while both tendons are taut; the oscillation frequency
drops as the payload's inertia predicts; ArmPlant.with_payload keeps every
other parameter; bad masses are refused.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from vsa_arm_control import model
from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, ContactParams, EndStopParams, initial_state, \
    payload_tuple
from test_plant import held_motor_params, oscillation_frequency

P = ArmParams()


def with_masses_in_links(p, payload):
    """The arm whose links carry the point masses (elbow, forearm tip) themselves."""
    def combine(link, mass):
        total = link.mass + mass
        com = min((link.mass * link.com + mass * link.length) / total, link.length)
        inertia = link.inertia + link.mass * (link.com - com) ** 2 \
            + mass * (link.length - com) ** 2
        return replace(link, mass=total, com=com, inertia=inertia)
    return replace(p, upper_arm=combine(p.upper_arm, payload[0]),
                   forearm=combine(p.forearm, payload[1]))


@pytest.mark.parametrize('payload', [(0.5, 0.0), (0.0, 0.7), (0.3, 1.2)])
def test_payload_equals_masses_in_the_links(payload):
    rng = np.random.default_rng(3)
    loaded = ArmPlant(P, payload=payload)
    reference = ArmPlant(with_masses_in_links(P, payload))
    for _ in range(50):
        x = initial_state(rng.uniform(-2.0, 2.0, 2), rng.uniform(0.0, 1.5, 4),
                          rng.uniform(-5.0, 5.0, 2), rng.uniform(-2.0, 2.0, 4))
        u = tuple(rng.uniform(-3.0, 3.0, 4)) + tuple(rng.uniform(-1.0, 1.0, 2))
        np.testing.assert_allclose(loaded.derivatives(0.0, x, u), reference.derivatives(0.0, x, u),
                                   rtol=1e-11, atol=1e-9)
        assert loaded.energy(x) == pytest.approx(reference.energy(x), rel=1e-12)


def test_power_balance_with_payload():
    """dE/dt = input power - dissipation with a payload: M, C, G change consistently."""
    plant = ArmPlant(P, payload=(0.4, 0.9))
    x = initial_state((0.5, -0.3), (0.9, 0.6, 0.4, 0.8), (1.0, -2.0), (0.3, -0.1, 0.2, 0.5))
    u = (0.7, -0.4, 0.3, -0.2, 0.15, -0.25)
    dx = plant.derivatives(0.0, x, u)
    eps = 1e-6
    grad = [(plant.energy(x[:i] + (x[i] + eps,) + x[i + 1:])
             - plant.energy(x[:i] + (x[i] - eps,) + x[i + 1:])) / (2 * eps) for i in range(12)]
    terms = np.array(grad) * np.array(dx)
    d1, d2, dm = P.upper_arm.damping, P.forearm.damping, P.actuator.motor_damping
    power = sum(t * v for t, v in zip(u[:4], x[8:12])) + u[4] * x[2] + u[5] * x[3] \
        - d1 * x[2] ** 2 - d2 * x[3] ** 2 - dm * sum(v * v for v in x[8:12])
    assert terms.sum() == pytest.approx(power, abs=1e-7 * np.abs(terms).sum())


@pytest.mark.parametrize('payload', [(0.0, 0.3), (0.5, 0.5), (0.0, 0.7)])
def test_static_deflection_is_gravity_torque_over_k(payload):
    """Motors held at K = 8 / 6 N m/rad: q = q0 - G(q)/K, G with the payload, both taut."""
    p = held_motor_params(upper_arm=dict(damping=3.0), forearm=dict(damping=1.0))
    stiffness, q_eq = (8.0, 6.0), (0.8, 0.3)
    theta = []
    for k, q in zip(stiffness, q_eq):
        total = model.sum_from_stiffness(p, k)
        diff = 2 * p.actuator.joint_pulley_radius / p.actuator.motor_pulley_radius * q
        theta += [(total + diff) / 2, (total - diff) / 2]
    sim = Simulation(ArmPlant(p, payload=payload), 1e-3, 1, initial_state(q_eq, theta))
    x = sim.run((0.0,) * 6, 8000)
    assert max(abs(v) for v in x[2:4]) < 1e-7
    q1, q2 = x[0], x[1]
    up, fo, g = p.upper_arm, p.forearm, p.gravity
    m_e, m_t = payload
    gravity = (g * (up.mass * up.com + (fo.mass + m_e + m_t) * up.length) * math.sin(q1)
               + g * (fo.mass * fo.com + m_t * fo.length) * math.sin(q1 + q2),
               g * (fo.mass * fo.com + m_t * fo.length) * math.sin(q1 + q2))
    for j in range(2):
        th1, th2 = x[4 + 2 * j], x[5 + 2 * j]
        assert min(model.tendon_stretch(p.actuator, x[j], th1, th2)) > 0.0     # both taut
        assert q_eq[j] - x[j] == pytest.approx(gravity[j] / stiffness[j], rel=1e-6)


@pytest.mark.parametrize('mass', [0.3, 0.7])
def test_elbow_payload_lowers_the_shoulder_frequency(mass):
    """Massless forearm, m_e at the elbow: w^2 = (K + g (m c + m_e l)) / (I + m c^2 + m_e l^2)."""
    k = 5.0
    p = held_motor_params(upper_arm=dict(damping=0.0),
                          forearm=dict(mass=0.0, inertia=1e-7, damping=0.0))
    half = model.sum_from_stiffness(p, k) / 2
    sim = Simulation(ArmPlant(p, payload=(mass, 0.0)), 1e-3, 4,
                     initial_state((0.01, 0.0), (half,) * 4))
    u, g = p.upper_arm, p.gravity
    expected = math.sqrt((k + g * (u.mass * u.com + mass * u.length))
                         / (u.inertia + u.mass * u.com ** 2 + mass * u.length ** 2))
    assert oscillation_frequency(sim, 0, 0.0, 3000) == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize('mass', [0.3, 0.7])
def test_tip_payload_lowers_the_elbow_frequency(mass):
    """Shoulder locked, m_t at the tip: w^2 = (K + g (m2 c2 + m_t l2)) / (I2 + m2 c2^2 + m_t l2^2).
    """
    k = 5.0
    p = held_motor_params(upper_arm=dict(inertia=1e6, damping=0.0), forearm=dict(damping=0.0))
    half = model.sum_from_stiffness(p, k) / 2
    sim = Simulation(ArmPlant(p, payload=(0.0, mass)), 1e-3, 1,
                     initial_state((0.0, 0.01), (half,) * 4))
    f, g = p.forearm, p.gravity
    expected = math.sqrt((k + g * (f.mass * f.com + mass * f.length))
                         / (f.inertia + f.mass * f.com ** 2 + mass * f.length ** 2))
    assert oscillation_frequency(sim, 1, 0.0, 2000) == pytest.approx(expected, rel=2e-4)


def test_with_payload_keeps_the_rest():
    contact = ContactParams(enabled=True, height=-0.3)
    stops = EndStopParams(margin=0.05)
    plant = ArmPlant(P, contact, stops).with_payload([0.2, 0.4])
    assert (plant.params, plant.contact, plant.end_stops, plant.payload) == \
        (P, contact, stops, (0.2, 0.4))
    assert plant.with_payload((0.0, 0.0)).energy(initial_state((1.0, 0.5))) == \
        ArmPlant(P, contact, stops).energy(initial_state((1.0, 0.5)))


@pytest.mark.parametrize('bad', [(-0.1, 0.0), (0.0, math.nan), (0.0, math.inf), (1.0,),
                                 (1.0, 2.0, 3.0)])
def test_bad_payload_is_refused(bad):
    with pytest.raises(ValueError, match='payload'):
        payload_tuple(bad)
    with pytest.raises(ValueError, match='payload'):
        ArmPlant(P).with_payload(bad)
