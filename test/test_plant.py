"""The 2-DOF arm plant (vsa_arm_sim.plant) against analytic expectations.

Pins: spring tensions, joint torques (eq. 8) and actual stiffness (eq. 12 when
taut, the exact slope otherwise) equal model.py's independent numpy versions
(``joint_torques`` alone gives the outputs' joint torques, to the bit);
motor torque saturation and the motor equation; the rigid-body equations
(M(q) from the textbook formula, gravity from model.gravity_torques, end-stop
torques beyond model.limits +- margin, the power balance dE/dt = input power
- dissipation, which pins Coriolis terms and the stops' energy); the
contact force and its Jacobian mapping; with the motors held, the joint
settles where eq. 14 says (q0 - T/K when taut, the exact root when a tendon is
slack); small oscillations at sqrt(K/M) for the paper's single joint, the
elbow alone, and the coupled modes of the whole arm.
"""

from dataclasses import replace
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from vsa_arm_control import model
from vsa_arm_control.model import ArmParams, gravity_torques
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, ContactParams, EndStopParams, derivatives, \
    initial_state

DEFAULT = ArmParams()
ZERO_U = (0.0,) * 6

STATES = [  # (q1, q2), (theta1..4), (dq1, dq2), (dtheta1..4)
    ((0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0), (0.0,) * 4),
    ((0.5, -0.3), (0.9, 0.6, 0.4, 0.8), (1.0, -2.0), (0.3, -0.1, 0.2, 0.5)),
    ((1.2, 0.8), (0.05, 0.0, 0.0, 0.05), (-0.5, 0.7), (0.0, 0.1, -0.2, 0.0)),   # slack
    ((-0.7, 1.9), (1.5, 1.5, 0.1, 2.5), (3.0, 1.0), (-1.0, 0.0, 0.0, 1.0)),
    ((2.5, -2.0), (-1.0, 2.0, 1.0, -1.0), (0.0, 0.0), (0.0,) * 4),   # fully slack, in stops
    ((-2.13, 2.16), (0.3, 0.2, 0.4, 0.1), (-1.5, 2.0), (0.0, 0.5, 0.0, -0.5)),  # into the stops
    ((2.12, -2.11), (0.3, 0.2, 0.4, 0.1), (-1.5, 2.0), (0.0, 0.5, 0.0, -0.5)),  # leaving them
]


def stop_torques(p, x, stops=EndStopParams()):
    """End stops at limits -+ margin: tau = max(0, pen (k + c pen')) pushing back."""
    out = []
    for j in range(2):
        q, w = x[j], x[2 + j]
        k, c = stops.stiffness[j], stops.damping[j]
        below = p.limits.lower[j] - stops.margin - q
        above = q - p.limits.upper[j] - stops.margin
        if below > 0.0:
            out.append(max(k * below - c * below * w, 0.0))
        elif above > 0.0:
            out.append(-max(k * above + c * above * w, 0.0))
        else:
            out.append(0.0)
    return np.array(out)


def state(s):
    return initial_state(s[0], s[1], s[2], s[3])


def mass_matrix(p, q2):
    """Textbook planar 2-link inertia matrix (joint 2 relative to link 1)."""
    u, f = p.upper_arm, p.forearm
    m22 = f.inertia + f.mass * f.com ** 2
    m12 = m22 + f.mass * u.length * f.com * math.cos(q2)
    m11 = u.inertia + u.mass * u.com ** 2 + m22 + f.mass * (
        u.length ** 2 + 2 * u.length * f.com * math.cos(q2))
    return np.array([[m11, m12], [m12, m22]])


def held_motor_params(p=DEFAULT, **links):
    """Motors so heavy (gear ratio 1e8) that they stay put: 'motors held'."""
    p = replace(p, actuator=replace(p.actuator, gear_ratio=1e8))
    for name, changes in links.items():
        p = replace(p, **{name: replace(getattr(p, name), **changes)})
    return p


@pytest.mark.parametrize('s', STATES)
def test_outputs_match_model(s):
    x = state(s)
    out = ArmPlant().outputs(x)
    q, th = x[0:2], x[4:8]
    for j in range(2):
        f1, f2 = model.tendon_tensions(DEFAULT, q[j], th[2 * j], th[2 * j + 1])
        assert_allclose(out.tension[2 * j:2 * j + 2], (f1, f2), rtol=1e-13, atol=1e-12)
        assert out.joint_torque[j] == pytest.approx(
            model.joint_torque(DEFAULT, q[j], th[2 * j], th[2 * j + 1]), rel=1e-12, abs=1e-12)
        assert out.stiffness[j] == pytest.approx(
            model.joint_stiffness(DEFAULT, q[j], th[2 * j], th[2 * j + 1]), rel=1e-12, abs=1e-14)
    assert min(out.tension) >= 0.0
    assert out.contact_force == (0.0, 0.0)
    assert_allclose(out.stop_torque, stop_torques(DEFAULT, x), rtol=1e-13)


@pytest.mark.parametrize('payload', [(0.0, 0.0), (0.4, 1.2)])
def test_joint_torques_are_the_outputs_joint_torque(payload):
    plant = ArmPlant(payload=payload)
    rng = np.random.default_rng(3)
    states = [state(s) for s in STATES] + [tuple(v) for v in rng.uniform(-2.5, 2.5, (200, 12))]
    for x in states:       # taut, slack and fully slack tendons: the same floats
        assert plant.joint_torques(x) == plant.outputs(x).joint_torque


def test_stiffness_is_eq12_when_taut():
    th = (0.9, 0.6, 0.4, 0.8)
    out = ArmPlant().outputs(initial_state((0.1, -0.1), th))
    for j in range(2):
        assert out.stiffness[j] == pytest.approx(
            model.stiffness_from_sum(DEFAULT, th[2 * j] + th[2 * j + 1]), rel=1e-12)


@pytest.mark.parametrize('command, applied', [(1.5, 1.5), (-2.0, -2.0), (6.0, 6.0),
                                              (9.0, 6.0), (-100.0, -6.0)])
def test_motor_equation_and_saturation(command, applied):
    x = state(STATES[1])
    plant = ArmPlant()
    assert plant.saturate((command,) * 4) == (applied,) * 4
    dx = plant.derivatives(0.0, x, (command, 0.0, 0.0, 0.0, 0.0, 0.0))
    f1 = plant.outputs(x).tension[0]
    act = DEFAULT.actuator
    expected = (applied - act.motor_damping * x[8]
                - act.motor_pulley_radius * f1) / act.motor_inertia
    assert dx[8] == pytest.approx(expected, rel=1e-12)
    assert dx[4:8] == x[8:12] and dx[0:2] == x[2:4]


@pytest.mark.parametrize('s', STATES)
@pytest.mark.parametrize('ext', [(0.0, 0.0), (0.3, -0.2)])
def test_link_equation_at_rest(s, ext):
    """Zero joint velocity: M(q) q'' = tau_E + tau_ext + tau_stop - G(q)."""
    x = initial_state(s[0], s[1])
    dx = derivatives(0.0, x, (0.0,) * 4 + ext, DEFAULT)
    tau_e = np.array(ArmPlant().outputs(x).joint_torque)
    expected = np.linalg.solve(mass_matrix(DEFAULT, x[1]),
                               tau_e + np.array(ext) + stop_torques(DEFAULT, x)
                               - gravity_torques(DEFAULT, x[0], x[1]))
    assert_allclose(dx[2:4], expected, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize('s', STATES)
@pytest.mark.parametrize('contact', [None, ContactParams(enabled=True, height=-0.2)])
def test_power_balance(s, contact):
    """dE/dt = tau_M . theta' + tau_ext . q' - dissipation (pins M, Coriolis, contact, stops)."""
    plant = ArmPlant(DEFAULT, contact)
    x = state(s)
    u = (0.7, -0.4, 9.0, -0.2, 0.15, -0.25)   # the third saturates to 6 N m
    dx = plant.derivatives(0.0, x, u)
    eps = 1e-5
    grad = [(plant.energy(x[:i] + (x[i] + eps,) + x[i + 1:])
             - plant.energy(x[:i] + (x[i] - eps,) + x[i + 1:])) / (2 * eps) for i in range(12)]
    terms = np.array(grad) * np.array(dx)
    de_dt = float(terms.sum())
    tau_m = plant.saturate(u[:4])
    d = (DEFAULT.upper_arm.damping, DEFAULT.forearm.damping)
    power = sum(t * v for t, v in zip(tau_m, x[8:12])) + u[4] * x[2] + u[5] * x[3] \
        - d[0] * x[2] ** 2 - d[1] * x[3] ** 2 - DEFAULT.actuator.motor_damping * sum(
            v * v for v in x[8:12])
    out = plant.outputs(x)
    if out.contact_force[1] > 0.0:   # Hunt-Crossley damper power, -c d (d')^2
        depth = contact.height - out.tip_position[1]
        vy = (x[2] * (DEFAULT.upper_arm.length * math.sin(x[0])
                      + DEFAULT.forearm.length * math.sin(x[0] + x[1]))
              + x[3] * DEFAULT.forearm.length * math.sin(x[0] + x[1]))
        power -= contact.damping * depth * vy * vy
    stops = EndStopParams()
    for j in range(2):   # stop damper power, -c pen (pen')^2, while the stop pushes
        if stop_torques(DEFAULT, x)[j] != 0.0:
            pen = max(DEFAULT.limits.lower[j] - stops.margin - x[j],
                      x[j] - DEFAULT.limits.upper[j] - stops.margin)
            power -= stops.damping[j] * pen * x[2 + j] ** 2
    # finite-difference rounding scales with the largest terms (accelerations
    # reach 1e4 rad/s^2 in these states); a Coriolis error would be ~0.1 W
    assert de_dt == pytest.approx(power, abs=1e-7 * np.abs(terms).sum() + 1e-9)


def test_contact_force_maps_through_jacobian():
    contact = ContactParams(enabled=True, height=-0.45, stiffness=2e4, damping=500.0)
    x = initial_state((0.5, -0.1), (0.7, 0.7, 0.7, 0.7), (-0.4, 0.3))
    on, off = ArmPlant(DEFAULT, contact), ArmPlant(DEFAULT)
    out = on.outputs(x)
    depth = contact.height - out.tip_position[1]
    assert depth > 0.0
    eps = 1e-7
    jac = np.zeros((2, 2))
    for j in range(2):
        xp = list(x)
        xm = list(x)
        xp[j] += eps
        xm[j] -= eps
        jac[:, j] = (np.array(off.outputs(xp).tip_position)
                     - np.array(off.outputs(xm).tip_position)) / (2 * eps)
    vy = jac[1] @ np.array(x[2:4])
    fy = depth * (contact.stiffness - contact.damping * vy)
    assert out.contact_force == pytest.approx((0.0, fy), rel=1e-6)
    m = mass_matrix(DEFAULT, x[1])
    dq_on = np.array(on.derivatives(0.0, x, ZERO_U)[2:4])
    dq_off = np.array(off.derivatives(0.0, x, ZERO_U)[2:4])
    assert_allclose(m @ (dq_on - dq_off), jac.T @ np.array([0.0, fy]), rtol=1e-6)
    # above the surface: no force, no effect
    high = replace(contact, height=-0.6)
    assert ArmPlant(DEFAULT, high).outputs(x).contact_force == (0.0, 0.0)
    assert ArmPlant(DEFAULT, high).derivatives(0.0, x, ZERO_U) == off.derivatives(0.0, x, ZERO_U)


def test_rejects_singular_forearm_and_bad_contact():
    with pytest.raises(ValueError, match='forearm'):
        ArmPlant(held_motor_params(forearm=dict(mass=0.0, inertia=0.0)))
    with pytest.raises(ValueError, match='contact.stiffness'):
        ArmPlant(DEFAULT, ContactParams(stiffness=0.0))
    with pytest.raises(ValueError, match='contact.height'):
        ArmPlant(DEFAULT, ContactParams(height=math.nan))


def settle(params, x0, u=ZERO_U, seconds=6.0, contact=None):
    sim = Simulation(ArmPlant(params, contact), dt=1e-3, substeps=1, x0=x0)
    return sim.run(u, int(seconds / 1e-3))


@pytest.mark.parametrize('stiffness, q_target', [((5.0, 5.0), (0.6, -0.3)),
                                                 ((8.0, 3.0), (-0.4, 0.9)),
                                                 ((6.0, 3.0), (1.0, 0.2))])
def test_held_motors_settle_at_eq14(stiffness, q_target):
    """Motors held at the eq. 15 angles for zero load: the arm sags to q0 - G/K."""
    p = held_motor_params(upper_arm=dict(damping=0.5), forearm=dict(damping=0.5))
    theta = []
    for k, q in zip(stiffness, q_target):
        total = model.sum_from_stiffness(p, k)
        diff = 2 * p.actuator.joint_pulley_radius / p.actuator.motor_pulley_radius * q
        theta += [(total + diff) / 2, (total - diff) / 2]
    x = settle(p, initial_state(q_target, theta))
    assert max(abs(v) for v in x[2:4]) < 1e-6
    load = gravity_torques(p, x[0], x[1])     # the torque the springs supply
    th = x[4:8]
    for j in range(2):
        q0 = model.equilibrium_offset(p, th[2 * j], th[2 * j + 1])
        k = model.stiffness_from_sum(p, th[2 * j] + th[2 * j + 1])
        assert x[j] == pytest.approx(q0 - load[j] / k, abs=1e-7)     # eq. 14
        assert ArmPlant(p).outputs(x).stiffness[j] == pytest.approx(k, rel=1e-9)
    assert x[0] < q_target[0] or q_target[0] < 0  # gravity pulled it down


@pytest.mark.parametrize('external', [(0.4, -0.1), (-1.0, 0.25)])
def test_external_torque_deflection_is_eq14(external):
    """No gravity: q = q0 + tau_ext / K exactly (eq. 14 with T = -tau_ext)."""
    p = held_motor_params(upper_arm=dict(damping=0.5), forearm=dict(damping=0.5))
    p = replace(p, gravity=0.0)
    theta = (0.9, 0.7, 0.6, 0.8)
    x = settle(p, initial_state((0.0, 0.0), theta), u=(0.0,) * 4 + external)
    th = x[4:8]
    for j in range(2):
        q0 = model.equilibrium_offset(p, th[2 * j], th[2 * j + 1])
        k = model.stiffness_from_sum(p, th[2 * j] + th[2 * j + 1])
        assert x[j] == pytest.approx(q0 + external[j] / k, abs=1e-8)


def test_slack_tendon_equilibrium_is_exact_root():
    """Soft joints under a large load: a tendon goes slack; eq. 14 no longer holds."""
    p = held_motor_params(upper_arm=dict(damping=0.5), forearm=dict(damping=0.5))
    p = replace(p, gravity=0.0)
    external = (0.3, -0.2)
    x = settle(p, initial_state((0.0, 0.0), (0.2, 0.2, 0.15, 0.15)), u=(0.0,) * 4 + external)
    th = x[4:8]
    for j in range(2):
        dl = model.tendon_stretch(p.actuator, x[j], th[2 * j], th[2 * j + 1])
        assert min(dl) < 0.0      # really slack
        assert x[j] == pytest.approx(
            model.equilibrium(p, th[2 * j], th[2 * j + 1], -external[j]), abs=1e-8)
        eq14 = model.equilibrium_offset(p, th[2 * j], th[2 * j + 1]) + external[j] / (
            model.stiffness_from_sum(p, th[2 * j] + th[2 * j + 1]))
        assert abs(x[j] - eq14) > 5e-3
        # the actual stiffness is the exact slope, no longer eq. 12
        k = ArmPlant(p).outputs(x).stiffness[j]
        assert k == pytest.approx(model.joint_stiffness(p, x[j], th[2 * j], th[2 * j + 1]))
        assert abs(k - model.stiffness_from_sum(p, th[2 * j] + th[2 * j + 1])) > 0.1


def test_resting_on_contact_balances_through_jacobian():
    """Tip resting on the floor: tau_E + J^T F = G at rest."""
    p = held_motor_params(upper_arm=dict(damping=0.5), forearm=dict(damping=0.5))
    contact = ContactParams(enabled=True, height=-0.45, stiffness=1e4, damping=1e4)
    x = settle(p, initial_state((0.9, -0.9), (0.3, 0.3, 0.5, 0.5)), contact=contact)
    out = ArmPlant(p, contact).outputs(x)
    fy = out.contact_force[1]
    assert fy > 0.1
    assert out.tip_position[1] < contact.height
    l1, l2 = p.upper_arm.length, p.forearm.length
    jy = np.array([l1 * math.sin(x[0]) + l2 * math.sin(x[0] + x[1]), l2 * math.sin(x[0] + x[1])])
    assert_allclose(np.array(out.joint_torque) + jy * fy, gravity_torques(p, x[0], x[1]),
                    atol=1e-7)


def oscillation_frequency(sim, joint, q_eq, steps):
    """Angular frequency [rad/s] from zero crossings of q - q_eq (linear interpolation)."""
    t, prev, crossings = 0.0, sim.x[joint] - q_eq, []
    for _ in range(steps):
        sim.step(ZERO_U)
        t += sim.dt
        cur = sim.x[joint] - q_eq
        if prev < 0.0 <= cur or prev > 0.0 >= cur:
            crossings.append(t - sim.dt * cur / (cur - prev))
        prev = cur
    half_periods = np.diff(crossings)
    assert len(half_periods) >= 4
    return math.pi / half_periods.mean()


def undamped(p):
    return held_motor_params(p, upper_arm=dict(damping=0.0), forearm=dict(damping=0.0))


@pytest.mark.parametrize('k', [1.0, 5.0, 10.0])
@pytest.mark.parametrize('gravity', [0.0, model.GRAVITY])
def test_paper_single_joint_frequency(k, gravity):
    """Massless forearm: the paper's eq. 11 shoulder, omega = sqrt((K + m g L)/(I + m L^2))."""
    p = replace(undamped(DEFAULT), gravity=gravity,
                forearm=replace(DEFAULT.forearm, mass=0.0, inertia=1e-7, damping=0.0))
    half = model.sum_from_stiffness(p, k) / 2
    sim = Simulation(ArmPlant(p), 1e-3, 4, initial_state((0.01, 0.0), (half,) * 4))
    u = p.upper_arm
    expected = math.sqrt((k + u.mass * gravity * u.com) / (u.inertia + u.mass * u.com ** 2))
    assert oscillation_frequency(sim, 0, 0.0, 3000) == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize('k', [1.0, 5.0, 10.0])
def test_elbow_frequency_with_shoulder_locked(k):
    """Shoulder locked by a huge inertia: omega = sqrt((K + m2 g c2)/(I2 + m2 c2^2))."""
    p = held_motor_params(undamped(DEFAULT), upper_arm=dict(inertia=1e6, damping=0.0))
    half = model.sum_from_stiffness(p, k) / 2
    sim = Simulation(ArmPlant(p), 1e-3, 1, initial_state((0.0, 0.01), (half,) * 4))
    f = p.forearm
    expected = math.sqrt((k + f.mass * p.gravity * f.com) / (f.inertia + f.mass * f.com ** 2))
    assert oscillation_frequency(sim, 1, 0.0, 2000) == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize('stiffness', [(5.0, 5.0), (10.0, 2.0)])
def test_coupled_modes_match_linearisation(stiffness):
    """Whole arm hanging: each mode of (K + dG/dq, M(0)) oscillates at its eigenfrequency."""
    p = undamped(DEFAULT)
    theta = [v for k in stiffness for v in (model.sum_from_stiffness(p, k) / 2,) * 2]
    m = mass_matrix(p, 0.0)
    g1 = p.gravity * (p.upper_arm.mass * p.upper_arm.com + p.forearm.mass * p.upper_arm.length)
    g2 = p.gravity * p.forearm.mass * p.forearm.com
    k_total = np.diag(stiffness) + np.array([[g1 + g2, g2], [g2, g2]])
    eigvals, eigvecs = np.linalg.eig(np.linalg.solve(m, k_total))
    for lam, vec in zip(eigvals.real, eigvecs.T.real):
        vec = 0.01 * vec / np.abs(vec).max()
        sim = Simulation(ArmPlant(p), 1e-3, 1, initial_state(tuple(vec), theta))
        joint = int(np.argmax(np.abs(vec)))
        assert oscillation_frequency(sim, joint, 0.0, 2000) == pytest.approx(
            math.sqrt(lam), rel=5e-4)
