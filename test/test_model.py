"""Pins the VSA joint model (eqs. 1-14, docs/design.md, the physics) against analytic values.

Spring law with its slack extension, tendon geometry, joint torque, eq. 12
stiffness against the numerical slope, the eq. 14 equilibrium, the 2-link
gravity torques against the potential energy, parameter validation, the
config file against the code defaults, and ArmDynamics (the control loop's
rigid-body terms) against the module functions to the last bit.
"""

from dataclasses import replace
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from vsa_arm_control import config, model
from vsa_arm_control.model import ArmParams, LinkParams, SpringParams

P = ArmParams()
S = P.spring


def test_spring_fit_matches_eq1_in_si():
    # 1 cm stretch: 4.804 N/cm^2 * 1 + 1.574 N/cm * 1 + 2.571 N
    assert model.spring_force(S, 0.01) == pytest.approx(4.804 + 1.574 + 2.571, rel=1e-12)
    assert model.spring_force(S, 0.0) == pytest.approx(2.571)


def test_slack_extension_is_continuous_c1_monotone_and_nonnegative():
    dl = np.linspace(-0.05, 0.05, 20001)
    f = model.spring_force(S, dl)
    assert np.all(f >= 0.0)
    assert np.all(np.diff(f) >= 0.0)
    # No jump anywhere: each step is bounded by the largest slope times the grid step.
    step = dl[1] - dl[0]
    assert np.max(np.diff(f)) <= np.max(model.spring_slope(S, dl)) * step * (1 + 1e-9)
    eps = 1e-9
    assert model.spring_force(S, -eps) == pytest.approx(S.c, abs=1e-6)
    assert model.spring_slope(S, -eps) == pytest.approx(model.spring_slope(S, eps), rel=1e-6)
    assert model.spring_force(S, -S.c / S.b) == pytest.approx(0.0, abs=1e-12)
    assert model.spring_force(S, -1.0) == 0.0
    assert model.spring_slope(S, -1.0) == 0.0


@pytest.mark.parametrize('dl', [-0.03, -0.01, -1e-4, 1e-4, 0.02, 0.1, 0.2])
def test_spring_slope_is_the_derivative(dl):
    h = 1e-7
    numeric = (model.spring_force(S, dl + h) - model.spring_force(S, dl - h)) / (2 * h)
    if abs(dl + S.c / S.b) > 2 * h:
        assert model.spring_slope(S, dl) == pytest.approx(numeric, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize('tension', [0.5, 1.0, 2.571, 3.0, 50.0, 2500.0])
def test_spring_stretch_inverts_force(tension):
    assert model.spring_force(S, model.spring_stretch(S, tension)) == pytest.approx(tension,
                                                                                    rel=1e-12)


def test_spring_stretch_refuses_negative_tension():
    with pytest.raises(ValueError):
        model.spring_stretch(S, -1.0)


def test_stiffness_range_endpoints():
    assert P.stiffness_min == pytest.approx(0.50368, rel=1e-12)   # 2 b RJ^2
    assert P.stiffness_max == pytest.approx(10.03, abs=0.01)      # theta sum 3.1 rad


@pytest.mark.parametrize('q,th1,th2', [(0.0, 0.5, 0.5), (0.3, 1.2, 0.4), (-0.2, 0.1, 0.9),
                                       (0.05, 1.5, 1.5)])
def test_eq12_stiffness_equals_numerical_slope_when_taut(q, th1, th2):
    h = 1e-6
    numeric = -(model.joint_torque(P, q + h, th1, th2)
                - model.joint_torque(P, q - h, th1, th2)) / (2 * h)
    assert model.stiffness_from_sum(P, th1 + th2) == pytest.approx(numeric, rel=1e-7)
    assert model.joint_stiffness(P, q, th1, th2) == pytest.approx(numeric, rel=1e-7)


def test_joint_torque_is_linear_on_taut_region():
    th1, th2 = 1.0, 0.6
    k = model.stiffness_from_sum(P, th1 + th2)
    q0 = model.equilibrium_offset(P, th1, th2)
    for q in np.linspace(-0.2, 0.4, 7):
        assert model.joint_torque(P, q, th1, th2) == pytest.approx(k * (q0 - q), abs=1e-12)


def test_local_stiffness_drops_where_a_tendon_goes_slack():
    # theta1 = 0: positive q unloads tendon 1 (eq. 3) into the slack ramp.
    th1, th2 = 0.0, 0.4
    rj = P.actuator.joint_pulley_radius
    taut = model.stiffness_from_sum(P, th1 + th2)
    ramp = model.joint_stiffness(P, 0.01, th1, th2)
    dl2 = P.actuator.motor_pulley_radius * th2 + rj * 0.01
    assert ramp == pytest.approx(rj ** 2 * (S.b + 2 * S.a * dl2 + S.b))
    assert ramp < taut + 2 * S.a * rj ** 3 * 0.01 + 1e-12


def test_motor_load_torques_eqs_9_10():
    f1, f2 = model.tendon_tensions(P, 0.1, 1.0, 0.5)
    m1, m2 = model.motor_load_torques(P, 0.1, 1.0, 0.5)
    assert (m1, m2) == pytest.approx((0.02 * f1, 0.02 * f2))


@pytest.mark.parametrize('th1,th2,load', [(0.8, 0.6, 0.0), (1.0, 0.4, 0.3), (0.7, 0.7, -0.2)])
def test_equilibrium_eq14_when_taut(th1, th2, load):
    q = model.equilibrium(P, th1, th2, load)
    k = model.stiffness_from_sum(P, th1 + th2)
    assert q == pytest.approx(model.equilibrium_offset(P, th1, th2) - load / k, abs=1e-12)
    assert model.joint_torque(P, q, th1, th2) == pytest.approx(load, abs=1e-12)


def test_equilibrium_with_a_slack_tendon_is_the_exact_root():
    q = model.equilibrium(P, 0.05, 0.05, 0.6)
    assert model.joint_torque(P, q, 0.05, 0.05) == pytest.approx(0.6, abs=1e-9)
    _, dl2 = model.tendon_stretch(P.actuator, q, 0.05, 0.05)
    assert dl2 < 0.0      # a positive load lowers q, unloading tendon 2 (eq. 4)


def test_equilibrium_far_into_slack_still_balances_the_load():
    # One tendon fully slack: tau_E = RJ F1 alone, still unbounded (quadratic).
    q = model.equilibrium(P, 0.0, 0.0, 20.0)
    assert model.joint_torque(P, q, 0.0, 0.0) == pytest.approx(20.0, rel=1e-9)


def test_shoulder_gravity_of_table1_link_alone():
    alone = replace(P, forearm=LinkParams(mass=0.0, length=0.25, com=0.125, inertia=0.0))
    g = model.gravity_torques(alone, 1.0, 0.0)
    assert g[0] == pytest.approx(0.303 * 9.81 * 0.30 * math.sin(1.0), rel=1e-12)  # 0.750 N m
    assert g[0] == pytest.approx(0.750, abs=1e-3)
    assert g[1] == 0.0


@pytest.mark.parametrize('q1,q2', [(0.0, 0.0), (0.7, -0.3), (1.5, 1.0), (-0.4, 2.0)])
def test_gravity_torques_are_the_potential_gradient(q1, q2):
    u, f, g = P.upper_arm, P.forearm, P.gravity

    def potential(a, b):
        return -g * (u.mass * u.com * math.cos(a)
                     + f.mass * (u.length * math.cos(a) + f.com * math.cos(a + b)))

    h = 1e-6
    grad = [(potential(q1 + h, q2) - potential(q1 - h, q2)) / (2 * h),
            (potential(q1, q2 + h) - potential(q1, q2 - h)) / (2 * h)]
    assert_allclose(model.gravity_torques(P, q1, q2), grad, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize('overrides,needle', [
    ({'spring.a': -1.0}, 'spring.a'),
    ({'spring.c': math.nan}, 'spring.c'),
    ({'actuator.motor_pulley_radius': 0.0}, 'actuator.motor_pulley_radius'),
    ({'upper_arm.mass': -0.3}, 'upper_arm.mass'),
    ({'forearm.com': 0.5}, 'forearm.com'),
    ({'spring.max_tension': 1.0}, 'spring.max_tension'),
])
def test_validate_names_the_bad_field(overrides, needle):
    bad = model.with_overrides(P, overrides)
    with pytest.raises(ValueError, match=needle.replace('.', r'\.')):
        bad.validate()


def test_defaults_validate_and_flatten_round_trips():
    P.validate()
    assert model.with_overrides(ArmParams(), model.flatten(P)) == P


def test_unknown_override_is_refused():
    with pytest.raises(KeyError):
        model.with_overrides(P, {'spring.d': 1.0})


def test_config_file_equals_code_defaults_and_writes_floats():
    path = config.find_params_file()
    assert config.arm_params_from_file(path) == ArmParams()
    flat = config.node_parameters(path, '/**')
    model_values = {k: v for k, v in flat.items() if k.startswith('model.')}
    assert set(model_values) == {'model.' + k for k in model.flatten(P)}
    assert all(isinstance(v, float) or all(isinstance(e, float) for e in v)
               for v in model_values.values())


def test_spring_params_are_si():
    assert SpringParams().a == 4.804e4 and SpringParams().b == 157.4


def test_config_is_found_where_the_install_put_it():
    """From a pip install the file comes from <prefix>/share/vsa_arm/config, not the source."""
    import sys
    from pathlib import Path

    import vsa_arm_control
    path = config.find_params_file()
    assert path.is_file() and path.name == 'vsa_arm.yaml'
    installed = 'site-packages' in Path(vsa_arm_control.__file__).parts
    if installed:   # a regular (non-editable) pip install, as in CI
        assert path == Path(sys.prefix) / 'share' / 'vsa_arm' / 'config' / 'vsa_arm.yaml'
    else:           # a source checkout / editable install
        assert path.parent.parent == Path(vsa_arm_control.__file__).resolve().parents[1]


def test_inverse_dynamics_matches_the_plant_equations():
    """tau from inverse_dynamics, applied as spring torque, gives back q_ddot in the plant's
    own rigid-body equations (vsa_arm_sim.plant, an independent implementation)."""
    from vsa_arm_sim.plant import ArmPlant
    plant = ArmPlant(P)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, dq, ddq = rng.uniform(-1.5, 1.5, 2), rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2)
        tau = model.inverse_dynamics(P, q, dq, ddq)
        # motors at rest; supply tau as an external torque with slack springs (no spring torque)
        x = (*q, *dq, -10.0, -10.0, -10.0, -10.0, 0.0, 0.0, 0.0, 0.0)
        acc = plant.accelerations(*x, 0.0, 0.0, 0.0, 0.0, tau[0], tau[1])
        assert_allclose(acc[:2], ddq, rtol=1e-9, atol=1e-9)


def test_arm_dynamics_equals_the_module_functions_and_caches_nothing_stale():
    """ArmDynamics (constants worked out once) gives exactly the module functions' terms;
    the cached stiffness range of ArmParams follows each new set of parameters."""
    from vsa_arm_control.arm_dynamics import ArmDynamics
    other = model.with_overrides(P, {'forearm.mass': 0.35, 'upper_arm.com': 0.2,
                                     'gravity': 9.7})
    rng = np.random.default_rng(11)
    for p in (P, other):
        body = ArmDynamics(p)
        for q1, q2, w1, w2, a1, a2 in rng.uniform(-4.0, 4.0, (200, 6)).tolist():
            assert tuple(model.gravity_torques(p, q1, q2)) == body.gravity(q1, q2)
            assert model.mass_matrix(p, q2).tolist() == [list(r) for r in body.mass_matrix(q2)]
            tau, g = body.inverse_dynamics_and_gravity((q1, q2), (w1, w2), (a1, a2))
            assert tau == model.inverse_dynamics(p, (q1, q2), (w1, w2), (a1, a2))
            assert g == body.gravity(q1, q2)
            still = body.inverse_dynamics((q1, q2), (0.0, 0.0), (0.0, 0.0))
            assert still == g                              # at rest: gravity alone
    assert other.stiffness_max == model.stiffness_from_sum(other, other.actuator.theta_sum_max)
    softer = model.with_overrides(P, {'spring.b': 100.0})
    assert softer.stiffness_min == model.stiffness_from_sum(softer, 0.0) != P.stiffness_min
