"""The plant's mechanical end stops (vsa_arm_sim.plant, EndStopParams).

Pins: the stops sit at model.limits -+ margin and act only beyond them (inside,
the dynamics and hence every equilibrium are unchanged, to the bit); the stop
torque starts from zero at contact whatever the speed (Hunt-Crossley, no force
jump); a 30 rad/s runaway driven by a saturated motor ends resting against
the stop, within the margin + 3 degrees of the software limit, balanced by the
stop torque; the energy an impact loses equals the stop damper's dissipated
work; the stop frequency check uses the smallest effective inertia of each
joint (the defaults give omega dt = 0.52 and 0.67 at 1 ms); bad stop
parameters are refused by name.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from vsa_arm_control.model import ArmParams, JointLimits, mass_matrix
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, EndStopParams, initial_state
from vsa_arm_sim.plant_params import stop_frequency_steps

P = ArmParams()
STOPS = EndStopParams()
# joint damping 0.5 N m s/rad, motor damping 1 N m s/rad (as a PID's D term would
# add): the other joint and the motor on its tendon settle within the test's 3 s
DAMPED = replace(P, upper_arm=replace(P.upper_arm, damping=0.5),
                 forearm=replace(P.forearm, damping=0.5),
                 actuator=replace(P.actuator, motor_damping=1.0))
ZERO_U = (0.0,) * 6


def undamped(p):
    return replace(p, upper_arm=replace(p.upper_arm, damping=0.0),
                   forearm=replace(p.forearm, damping=0.0),
                   actuator=replace(p.actuator, motor_damping=0.0))


def test_stops_sit_at_limits_plus_margin():
    p = replace(P, limits=JointLimits(lower=(-1.0, -0.5), upper=(1.5, 0.8)))
    stops = EndStopParams(margin=0.2)
    plant = ArmPlant(p, end_stops=stops)
    assert plant.stop_positions == pytest.approx((-1.2, 1.7, -0.7, 1.0))
    theta = (0.5, 0.5, 0.5, 0.5)
    for joint, stop, sign in ((0, -1.2, 1.0), (0, 1.7, -1.0), (1, -0.7, 1.0), (1, 1.0, -1.0)):
        for offset, expect_zero in ((0.01 * sign, True), (-0.01 * sign, False)):
            q = [0.0, 0.0]
            q[joint] = stop + offset
            tau = plant.outputs(initial_state(q, theta)).stop_torque
            assert tau[1 - joint] == 0.0
            if expect_zero:
                assert tau[joint] == 0.0
            else:   # 0.01 rad in: k * 0.01, pushing back out
                assert tau[joint] == pytest.approx(sign * stops.stiffness[joint] * 0.01)
    off = ArmPlant(p, end_stops=replace(stops, enabled=False))
    assert off.stop_positions == (-math.inf, math.inf, -math.inf, math.inf)
    assert off.outputs(initial_state((3.0, -3.0))).stop_torque == (0.0, 0.0)


def test_dynamics_inside_the_stops_are_unchanged():
    rng = np.random.default_rng(7)
    on, off = ArmPlant(P), ArmPlant(P, end_stops=EndStopParams(enabled=False))
    lo, hi = on.stop_positions[0], on.stop_positions[1]
    for _ in range(200):
        x = initial_state(rng.uniform(lo, hi, 2), rng.uniform(-1.0, 2.0, 4),
                          rng.uniform(-30.0, 30.0, 2), rng.uniform(-5.0, 5.0, 4))
        u = tuple(rng.uniform(-8.0, 8.0, 4)) + tuple(rng.uniform(-1.0, 1.0, 2))
        assert on.derivatives(0.0, x, u) == off.derivatives(0.0, x, u)
        assert on.energy(x) == off.energy(x)


@pytest.mark.parametrize('speed', [0.1, 30.0, 150.0])
def test_stop_torque_starts_from_zero_at_contact(speed):
    """Hunt-Crossley: tau = p (k + c p') -> 0 as p -> 0, whatever the impact speed."""
    plant = ArmPlant(P)
    hi = plant.stop_positions[1]
    taus = [abs(plant.outputs(initial_state((hi + p, 0.0), joint_velocities=(speed, 0.0)))
                .stop_torque[0]) for p in (1e-9, 1e-6, 1e-3)]
    k, c = STOPS.stiffness[0], STOPS.damping[0]
    assert taus == pytest.approx([p * (k + c * speed) for p in (1e-9, 1e-6, 1e-3)], rel=1e-6)
    assert taus[0] < 2e-4


@pytest.mark.parametrize('joint', [0, 1], ids=['shoulder', 'elbow'])
@pytest.mark.parametrize('direction', [1.0, -1.0], ids=['upper', 'lower'])
def test_runaway_at_30_rad_s_ends_at_the_stop(joint, direction):
    """A saturated motor drives the joint from its software limit at 30 rad/s into the stop."""
    limit = (P.limits.upper if direction > 0 else P.limits.lower)[joint]
    stop = limit + direction * STOPS.margin
    q, w = [0.3, 0.3], [0.0, 0.0]
    q[joint], w[joint] = limit, 30.0 * direction
    # m1 pulls towards +q, m2 towards -q (eqs. 3-4); the pulling tendon starts
    # just taut at the limit, the other motor is far back so its tendon stays slack
    theta = [0.0, 0.0, 0.3, 0.3] if joint == 0 else [0.3, 0.3, 0.0, 0.0]
    pulling, slack = (2 * joint, 2 * joint + 1) if direction > 0 else (2 * joint + 1, 2 * joint)
    theta[pulling] = P.actuator.joint_pulley_radius / P.actuator.motor_pulley_radius * abs(limit)
    theta[slack] = -6.0
    u = [0.0] * 6
    u[pulling] = 9.0                                  # saturates at the 6 N m limit
    plant = ArmPlant(DAMPED)
    sim = Simulation(plant, 1e-3, 1, initial_state(q, theta, w))
    overtravel = 0.0
    for _ in range(3000):
        x = sim.step(tuple(u))
        overtravel = max(overtravel, direction * (x[joint] - limit))
    assert STOPS.margin < overtravel < STOPS.margin + math.radians(3.0)
    out = plant.outputs(x)
    assert abs(x[2 + joint]) < 1e-3                  # at rest ...
    assert direction * (x[joint] - stop) > 0.0        # ... pressed into the stop
    # balance on the joint: spring + stop torques hold the saturated motor's pull
    assert out.tension[slack] == 0.0
    assert out.tension[pulling] == pytest.approx(6.0 / P.actuator.motor_pulley_radius, rel=1e-3)
    spring = direction * P.actuator.joint_pulley_radius * out.tension[pulling]   # eq. 8
    assert out.stop_torque[joint] == pytest.approx(_gravity_on(joint, x) - spring, rel=1e-3)


def _gravity_on(joint, x):
    """Gravity torque [N m] on ``joint`` (positive lowers the link), model.gravity_torques."""
    from vsa_arm_control.model import gravity_torques
    return float(gravity_torques(DAMPED, x[0], x[1])[joint])


def test_impact_energy_loss_is_the_stop_dampers_work():
    """Everything else undamped: E(before) - E(after) = integral of c p (p')^2 dt."""
    p = replace(undamped(P), gravity=0.0)
    plant = ArmPlant(p)
    lo1, hi1, lo2, hi2 = plant.stop_positions
    c1, c2 = STOPS.damping
    x0 = initial_state((1.95, -1.95), (0.0, -6.0, -6.0, 0.0), (30.0, -30.0))  # tendons slack
    dt = 1e-5
    sim = Simulation(plant, dt, 1, x0)

    def damper_power(x):
        power = 0.0
        for q, w, lo, hi, c, tau in ((x[0], x[2], lo1, hi1, c1, plant.outputs(x).stop_torque[0]),
                                     (x[1], x[3], lo2, hi2, c2, plant.outputs(x).stop_torque[1])):
            if tau != 0.0:
                power += c * max(lo - q, q - hi) * w * w
        return power

    dissipated, prev = 0.0, damper_power(x0)
    for _ in range(int(0.03 / dt)):
        x = sim.step(ZERO_U)
        cur = damper_power(x)
        dissipated += 0.5 * (prev + cur) * dt
        prev = cur
    assert plant.outputs(x).stop_torque == (0.0, 0.0)   # both bounced off
    lost = plant.energy(x0) - plant.energy(x)
    assert lost > 0.1 * plant.energy(x0)
    assert lost == pytest.approx(dissipated, rel=1e-3)


def test_stop_frequency_uses_the_smallest_effective_inertia():
    """omega = sqrt(k / min over q2 of the joint's inertia with the other joint free)."""
    dets = [(np.linalg.det(m), m[0, 0], m[1, 1])
            for m in (mass_matrix(P, q2) for q2 in np.linspace(-math.pi, math.pi, 2001))]
    m_shoulder = min(d / m22 for d, _, m22 in dets)    # elbow free
    m_elbow = min(d / m11 for d, m11, _ in dets)       # shoulder free
    k, h = (3e4, 2e3), 5e-4
    assert stop_frequency_steps(P, k, h) == pytest.approx(
        (math.sqrt(k[0] / m_shoulder) * h, math.sqrt(k[1] / m_elbow) * h), rel=1e-6)
    assert stop_frequency_steps(P, STOPS.stiffness, 1e-3) == pytest.approx((0.52, 0.67),
                                                                           abs=0.01)


@pytest.mark.parametrize('stops, field', [
    (EndStopParams(margin=-0.1), 'end_stops.margin'),
    (EndStopParams(margin=math.nan), 'end_stops.margin'),
    (EndStopParams(stiffness=(0.0, 1e3)), 'end_stops.stiffness[0]'),
    (EndStopParams(damping=(1.0, -1.0)), 'end_stops.damping[1]'),
    (EndStopParams(stiffness=(1e4,)), 'end_stops.stiffness'),
])
def test_bad_stop_parameters_are_refused(stops, field):
    with pytest.raises(ValueError, match=field.replace('[', r'\[').replace(']', r'\]')):
        ArmPlant(P, end_stops=stops)
