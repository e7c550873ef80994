"""The fixed-step integrator (vsa_arm_sim.integrator) against scipy and physics.

Pins: rk4_step is 4th order; the fused arm stepper equals the generic RK4 on
plant.derivatives to rounding (with and without contact, into the end stops,
with a payload, with substeps); at dt = 1 ms the fixed-step run stays within
the stated error bounds of scipy's solve_ivp (DOP853, rtol = atol = 1e-12) on
scripted piecewise-constant motor torques (taut, slack and saturating) and
through contact and end-stop impacts; undamped, unforced motion conserves
energy to the stated tolerance, also bouncing off an end stop; the
Simulation wrapper keeps time, resets, and swaps the plant (a payload)
without recompiling the numba kernel; its contact_peak option leaves the
state unchanged and records the largest floor force at the sub-step ends
and the time in contact counted in sub-steps.

Error bounds at dt = 1 ms, checked at the 0.1 s segment ends (measured worst
case in brackets; the bounds leave a margin of 4 or more):
  free motion incl. slack and saturation, 2 s, substeps 1:
    |q| < 2e-6 rad (4.7e-7), |q'| < 5e-5 rad/s (1.1e-5),
    |theta| < 3e-6 rad (5.4e-7), |theta'| < 3e-6 rad/s (5.5e-7)
  contact impacts (k = 1e4 N/m, three bounces), 1 s:
    substeps 1: |q| < 3e-5 rad (4.4e-6); substeps 4: |q| < 5e-6 rad (8.4e-7)
  both joints into their end stops at 30 rad/s (default stops), 0.1 s, substeps 1:
    |q| < 4e-3 rad (8.9e-4), |q'| < 0.1 rad/s (0.023)
Energy (all damping 0, no input, 5 s): relative drift < 2e-6 (substeps 1);
with a contact spring, < 1e-3 (substeps 2); through the first end-stop
impacts (undamped stops, 0.1 s), < 3e-3 (7.6e-4; RK4 loses a little energy
in each impact, it never gains).
"""

from dataclasses import replace
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation, jit_kernel, make_arm_stepper, rk4_step
from vsa_arm_sim.plant import ArmPlant, ContactParams, EndStopParams, initial_state

DT = 1e-3
ZERO_U = (0.0,) * 6
TAUT = initial_state((0.5, -0.3), (0.9, 0.6, 0.4, 0.8), (1.0, -2.0))
SLACK = initial_state((1.0, 0.8), (0.05, 0.0, 0.0, 0.05))
DROP = initial_state((0.9, -0.9), (0.2, 0.2, 0.5, 0.5))   # tip 14 mm above a floor at -0.45 m
FLOOR = ContactParams(enabled=True, height=-0.45)
# 30 rad/s into the shoulder's upper stop (2.1 rad) and the elbow's lower one (-2.1 rad)
STOP = initial_state((2.05, -2.05), (0.9, 0.6, 0.4, 0.8), (30.0, -30.0))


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
@pytest.mark.parametrize('x0', [TAUT, SLACK, DROP, STOP])
@pytest.mark.parametrize('payload', [(0.0, 0.0), (0.4, 0.7)])
def test_fused_stepper_equals_generic_rk4(contact, substeps, x0, jit, payload):
    """Both forms of the one kernel: plain Python, and numba-compiled (CI installs it)."""
    plant = ArmPlant(ArmParams(), contact, payload=payload)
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
    """The tip drops onto the floor and bounces; motors hold their initial torque.

    The end stops are off: this swing reaches the elbow's stop after the
    bounces, and test_end_stop_impact_error_bound pins the stops.
    """
    plant = ArmPlant(ArmParams(), FLOOR, EndStopParams(enabled=False))
    rs = ArmParams().actuator.motor_pulley_radius
    hold = tuple(rs * f for f in plant.outputs(DROP).tension) + (0.0, 0.0)
    err = compare_with_solve_ivp(plant, DROP, [hold] * 10, substeps)
    assert err[0:2].max() < bound, err


def test_end_stop_impact_error_bound():
    """Both joints hit their stops at 30 rad/s and bounce back (motors free)."""
    err = compare_with_solve_ivp(ArmPlant(), STOP, [ZERO_U] * 2, 1, segment_steps=50)
    assert err[0:2].max() < 4e-3, err
    assert err[2:4].max() < 0.1, err


def undamped(params=ArmParams()):
    return replace(params, upper_arm=replace(params.upper_arm, damping=0.0),
                   forearm=replace(params.forearm, damping=0.0),
                   actuator=replace(params.actuator, motor_damping=0.0))


NO_STOPS = EndStopParams(enabled=False)
UNDAMPED_STOPS = EndStopParams(damping=(0.0, 0.0))


@pytest.mark.parametrize('x0, contact, stops, substeps, tolerance', [
    (TAUT, None, UNDAMPED_STOPS, 1, 2e-6),
    (SLACK, None, UNDAMPED_STOPS, 1, 2e-6),
    (DROP, replace(FLOOR, damping=0.0), NO_STOPS, 2, 1e-3),   # (it swings into a stop later)
    (STOP, None, UNDAMPED_STOPS, 1, 3e-3),
])
def test_energy_is_conserved_without_damping(x0, contact, stops, substeps, tolerance):
    plant = ArmPlant(undamped(), contact, stops)
    sim = Simulation(plant, DT, substeps, x0)
    e0 = plant.energy(x0)
    drift = 0.0
    for _ in range(100 if x0 is STOP else 5000):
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


@pytest.mark.parametrize('jit', [False, True], ids=['python', 'numba'])
def test_set_payload_swaps_the_plant_without_recompiling(jit):
    sim = Simulation(ArmPlant(), dt=DT, substeps=1, x0=TAUT, jit=jit)
    signatures = len(jit_kernel().signatures)
    sim.run(ZERO_U, 20)
    sim.set_payload((0.3, 0.5))
    assert sim.plant.payload == (0.3, 0.5) and sim.steps == 20
    x = sim.run(ZERO_U, 20)
    fresh = Simulation(ArmPlant(), dt=DT, substeps=1, x0=TAUT, jit=jit)
    fresh.run(ZERO_U, 20)
    fresh.set_plant(ArmPlant(payload=(0.3, 0.5)))
    assert fresh.run(ZERO_U, 20) == x
    assert x != Simulation(ArmPlant(), DT, 1, TAUT, jit=jit).run(ZERO_U, 40)
    assert len(jit_kernel().signatures) == signatures == 1


@pytest.mark.parametrize('jit', [False, True], ids=['python', 'numba'])
def test_contact_peak_is_the_largest_force_at_the_substep_ends(jit):
    plant = ArmPlant(ArmParams(), FLOOR, EndStopParams(enabled=False))
    n = 4
    tracked = Simulation(plant, DT, n, DROP, jit=jit, contact_peak=True)
    plain = Simulation(plant, DT, n, DROP, jit=jit)
    fine = Simulation(plant, DT / n, 1, DROP, jit=jit)     # one step per sub-step
    peaks, sampled = [], []
    for _ in range(150):
        x = tracked.step(ZERO_U)
        assert x == plain.step(ZERO_U)                    # the same state
        forces = [plant.outputs(fine.step(ZERO_U)).contact_force[1] for _ in range(n)]
        assert x == fine.x
        assert tracked.peak_contact_force == max(forces)
        assert tracked.contact_time == pytest.approx(DT / n * sum(f > 0.0 for f in forces))
        peaks.append(tracked.peak_contact_force)
        sampled.append(forces[-1])
    assert max(sampled) > 0.0 and max(peaks) > max(sampled)   # it bounced, between samples
    tracked.set_plant(ArmPlant())                              # no floor: no force
    tracked.step(ZERO_U)
    assert tracked.peak_contact_force == tracked.contact_time == 0.0
