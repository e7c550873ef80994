"""The fixed-step integrator (vsa_arm_sim.integrator) against scipy and physics.

Pins: rk4_step is 4th order; the fused arm stepper equals the generic RK4 on
plant.derivatives to rounding (with and without contact, with substeps);
at dt = 1 ms the fixed-step run stays within the stated error bounds of
scipy's solve_ivp (DOP853, rtol = atol = 1e-12) on scripted piecewise-constant
motor torques (taut, slack and saturating) and through contact impacts;
undamped, unforced motion conserves energy to the stated tolerance; the
Simulation wrapper keeps time and resets.

Error bounds at dt = 1 ms, checked at the 0.1 s segment ends (measured worst
case in brackets; the bounds leave a margin of 4 or more):
  free motion incl. slack and saturation, 2 s, substeps 1:
    |q| < 2e-6 rad (4.7e-7), |q'| < 5e-5 rad/s (1.1e-5),
    |theta| < 3e-6 rad (5.4e-7), |theta'| < 3e-6 rad/s (5.5e-7)
  contact impacts (k = 1e4 N/m, three bounces), 1 s:
    substeps 1: |q| < 3e-5 rad (4.4e-6); substeps 4: |q| < 5e-6 rad (8.4e-7)
Energy (all damping 0, no input, 5 s): relative drift < 2e-6 (substeps 1);
with a contact spring, < 1e-3 (substeps 2).
"""

from dataclasses import replace
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation, make_arm_stepper, rk4_step
from vsa_arm_sim.plant import ArmPlant, ContactParams, initial_state

DT = 1e-3
ZERO_U = (0.0,) * 6
TAUT = initial_state((0.5, -0.3), (0.9, 0.6, 0.4, 0.8), (1.0, -2.0))
SLACK = initial_state((1.0, 0.8), (0.05, 0.0, 0.0, 0.05))
DROP = initial_state((0.9, -0.9), (0.2, 0.2, 0.5, 0.5))   # tip 14 mm above a floor at -0.45 m
FLOOR = ContactParams(enabled=True, height=-0.45)


def torque_script(seed, segments=20, amplitude=1.5):
    """Piecewise-constant inputs, one per 0.1 s segment; some saturate (> 6 N m)."""
    rng = np.random.default_rng(seed)
    script = [tuple(rng.uniform(-amplitude, amplitude, 4)) + tuple(rng.uniform(-0.3, 0.3, 2))
              for _ in range(segments)]
    script[3] = (8.0, -9.0) + script[3][2:]
    return script


def compare_with_solve_ivp(plant, x0, script, substeps, segment_steps=100):
    """Max |fixed-step - solve_ivp| per state entry over the script."""
    step = make_arm_stepper(plant)
    x, ref = x0, np.array(x0)
    err = np.zeros(12)
    for u in script:
        for _ in range(segment_steps):
            x = step(x, u, DT, substeps)
        sol = solve_ivp(lambda t, y, u=u: plant.derivatives(t, y, u), (0.0, segment_steps * DT),
                        ref, method='DOP853', rtol=1e-12, atol=1e-12)
        assert sol.success
        ref = sol.y[:, -1]
        err = np.maximum(err, np.abs(np.array(x) - ref))
    return err


def test_rk4_is_fourth_order():
    """Harmonic oscillator: halving h divides the global error by ~16."""
    def f(t, x):
        return (x[1], -25.0 * x[0])

    def error(n):
        x = (1.0, 0.0)
        for i in range(n):
            x = rk4_step(f, i * 2.0 / n, x, 2.0 / n)
        return abs(x[0] - math.cos(10.0))

    ratio = error(200) / error(400)
    assert 15.0 < ratio < 17.0


@pytest.mark.parametrize('jit', [False, True], ids=['python', 'numba'])
@pytest.mark.parametrize('contact', [None, FLOOR])
@pytest.mark.parametrize('substeps', [1, 3])
@pytest.mark.parametrize('x0', [TAUT, SLACK, DROP])
def test_fused_stepper_equals_generic_rk4(contact, substeps, x0, jit):
    """Both forms of the one kernel: plain Python, and numba-compiled (CI installs it)."""
    plant = ArmPlant(ArmParams(), contact)
    step = make_arm_stepper(plant, jit=jit)
    assert step.jit == jit
    u = (0.4, -0.3, 7.0, 0.1, 0.05, -0.02)
    x_fused = x_generic = x0
    for _ in range(30):
        x_fused = step(x_fused, u, DT, substeps)
        x_generic = rk4_step(lambda t, x: plant.derivatives(t, x, u), 0.0, x_generic, DT,
                             substeps)
    np.testing.assert_allclose(x_fused, x_generic, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('x0, seed', [(TAUT, 1), (SLACK, 2), (TAUT, 3)])
def test_free_motion_error_bound(x0, seed):
    err = compare_with_solve_ivp(ArmPlant(), x0, torque_script(seed), substeps=1)
    assert err[0:2].max() < 2e-6, err          # q [rad]
    assert err[2:4].max() < 5e-5, err          # q' [rad/s]
    assert err[4:8].max() < 3e-6, err          # theta [rad]
    assert err[8:12].max() < 3e-6, err         # theta' [rad/s]


@pytest.mark.parametrize('substeps, bound', [(1, 3e-5), (4, 5e-6)])
def test_contact_impact_error_bound(substeps, bound):
    """The tip drops onto the floor and bounces; motors hold their initial torque."""
    plant = ArmPlant(ArmParams(), FLOOR)
    rs = ArmParams().actuator.motor_pulley_radius
    hold = tuple(rs * f for f in plant.outputs(DROP).tension) + (0.0, 0.0)
    err = compare_with_solve_ivp(plant, DROP, [hold] * 10, substeps)
    assert err[0:2].max() < bound, err


def undamped(params=ArmParams()):
    return replace(params, upper_arm=replace(params.upper_arm, damping=0.0),
                   forearm=replace(params.forearm, damping=0.0),
                   actuator=replace(params.actuator, motor_damping=0.0))


@pytest.mark.parametrize('x0, contact, substeps, tolerance', [
    (TAUT, None, 1, 2e-6),
    (SLACK, None, 1, 2e-6),
    (DROP, replace(FLOOR, damping=0.0), 2, 1e-3),
])
def test_energy_is_conserved_without_damping(x0, contact, substeps, tolerance):
    plant = ArmPlant(undamped(), contact)
    sim = Simulation(plant, DT, substeps, x0)
    e0 = plant.energy(x0)
    drift = 0.0
    for _ in range(5000):
        drift = max(drift, abs(plant.energy(sim.step(ZERO_U)) - e0))
    assert drift / e0 < tolerance


def test_damping_only_dissipates():
    plant = ArmPlant()
    sim = Simulation(plant, DT, 1, TAUT)
    energies = [plant.energy(sim.step(ZERO_U)) for _ in range(2000)]
    assert all(b <= a + 1e-12 for a, b in zip(energies, energies[1:]))


def test_simulation_time_reset_and_run():
    sim = Simulation(ArmPlant(), dt=DT, substeps=2, x0=TAUT)
    u = (0.2, 0.1, 0.0, 0.0, 0.0, 0.0)
    stepped = [sim.step(u) for _ in range(50)][-1]
    assert sim.time == pytest.approx(0.05)
    sim.reset()
    assert sim.x == TAUT and sim.time == 0.0
    assert sim.run(u, 50) == stepped
    with pytest.raises(ValueError):
        Simulation(ArmPlant(), dt=0.0)
    with pytest.raises(ValueError):
        Simulation(ArmPlant(), substeps=0)
