"""joint_sim's pure core (vsa_arm_sim.sim_core): inputs, stepping, fault hold, schema.

Pins: the schema's defaults are valid and the model-dependent checks refuse an
initial pose beyond the end stops, end stops too stiff for the RK4 step
(unless more substeps make it fit) and a max_motor_effort below the motor
limit; commands merge by motor name and time out to zero torque; lockstep
readiness needs every motor since the last step; every numeric input outside
its documented range (or non-finite) is refused by a ValueError naming the
field while the last good value stays; a payload takes effect at the next
step; a non-finite or absurd state stops the plant: the step is undone, the
fault names the state entry, the published state is the last good one with
zero velocities and zero applied torque, time keeps running, nothing but
reset restarts it; configure swaps the contact and stops keeping the state and
payload.
"""

import math

import pytest

from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, initial_state
from vsa_arm_sim.sim_core import FAULT_LIMITS, JOINT_SIM_SCHEMA, SimCore, sim_schema

P = ArmParams()
THETA0 = [0.7, 0.75, 0.6, 0.65]
Q0 = [0.2, -0.1]


def values(**changes):
    v = JOINT_SIM_SCHEMA.defaults()
    v.update({'initial.joint_positions': Q0, 'initial.motor_positions': THETA0})
    v.update({k.replace('__', '.'): val for k, val in changes.items()})
    assert sim_schema(P).validate(v) == []
    return v


def core(**changes):
    return SimCore(P, values(**changes), jit=False)


def test_schema_defaults_and_model_checks():
    schema = sim_schema(P)
    assert schema.validate(JOINT_SIM_SCHEMA.defaults()) == []
    bad = dict(JOINT_SIM_SCHEMA.defaults(), **{'initial.joint_positions': [2.2, 0.0]})
    assert any('initial.joint_positions' in r and 'end stops' in r for r in schema.validate(bad))
    bad = dict(JOINT_SIM_SCHEMA.defaults(), max_motor_effort=5.0)
    assert any(r.startswith('max_motor_effort') for r in schema.validate(bad))
    stiff = dict(JOINT_SIM_SCHEMA.defaults(), **{'end_stops.stiffness': [1e4, 3e3]})
    assert any(r.startswith('end_stops.stiffness') and 'substeps' in r
               for r in schema.validate(stiff))       # elbow: omega dt = 1.17 > 1
    assert schema.validate(dict(stiff, substeps=2)) == []
    assert JOINT_SIM_SCHEMA['substeps'].problem(0)
    assert 'step_rate' in JOINT_SIM_SCHEMA and 'motor_command_timeout' in JOINT_SIM_SCHEMA


def test_commands_merge_and_time_out():
    c = core(motor_command_timeout=0.05)
    c.command({'shoulder_m1': 1.5}, now=10.0)
    c.command({'elbow_m2': -50.0}, now=10.02)
    assert c.step(10.03) and c.applied == (1.5, 0.0, 0.0, -6.0)     # saturated at 6 N m
    assert c.step(10.06) and c.applied == (0.0, 0.0, 0.0, -6.0)     # shoulder_m1 too old
    assert c.step(10.08) and c.applied == (0.0, 0.0, 0.0, 0.0)
    assert c.steps == 3


def test_lockstep_ready_needs_every_motor_since_the_last_step():
    c = core(lockstep=True)
    c.command({'shoulder_m1': 1.0, 'shoulder_m2': 1.0, 'elbow_m1': 1.0}, now=0.0)
    assert not c.ready
    c.command({'elbow_m2': 1.0, 'shoulder_m1': 2.0}, now=100.0)    # no timeout in lockstep
    assert c.ready
    assert c.step(500.0) and c.applied == (2.0, 1.0, 1.0, 1.0)
    assert not c.ready


@pytest.mark.parametrize('setter, good, bad, field', [
    ('command', {'shoulder_m1': 60.0}, {'shoulder_m1': 1e308}, 'effort'),
    ('command', {'shoulder_m1': -60.0}, {'elbow_m1': math.nan}, 'effort'),
    ('set_external_torque', (50.0, -50.0), (50.1, 0.0), 'external_torque'),
    ('set_external_torque', (0.1, 0.2), (math.inf, 0.0), 'external_torque'),
    ('set_external_torque', (0.1, 0.2), (0.1,), 'external_torque'),
    ('set_payload', (5.0, 0.0), (0.0, 5.01), 'payload'),
    ('set_payload', (0.2, 0.3), (-0.1, 0.3), 'payload'),
    ('set_payload', (0.2, 0.3), (math.nan, 0.0), 'payload'),
])
def test_inputs_outside_their_range_are_refused(setter, good, bad, field):
    c = core()
    args = (0.0,) if setter == 'command' else ()
    getattr(c, setter)(good, *args)
    before = (dict(c._commands), c.external, c.sim.plant.payload)
    with pytest.raises(ValueError, match=field):
        getattr(c, setter)(bad, *args)
    assert (dict(c._commands), c.external, c.sim.plant.payload) == before


def test_payload_and_external_torque_take_effect_at_the_next_step():
    c = core(lockstep=True, substeps=2)
    offline = Simulation(ArmPlant(P, payload=(0.3, 0.5)), 1e-3, 2, initial_state(Q0, THETA0),
                         jit=False)
    c.set_payload((0.3, 0.5))
    c.set_external_torque((0.1, -0.05))
    torques = {'shoulder_m1': 0.9, 'shoulder_m2': 0.4, 'elbow_m1': -0.3, 'elbow_m2': 0.5}
    for _ in range(50):
        c.command(torques, 0.0)
        c.step(0.0)
    x = offline.run((0.9, 0.4, -0.3, 0.5, 0.1, -0.05), 50)
    assert c.state == x


def fault_by_a_runaway_motor():
    """shoulder_m1 unwinds at full torque: its tendon goes slack, the motor spins past -100 rad."""
    c = core(lockstep=True)
    for n in range(3000):
        c.command({'shoulder_m1': -6.0, 'shoulder_m2': 0.0, 'elbow_m1': 0.0, 'elbow_m2': 0.0},
                  0.0)
        if not c.step(0.0):
            return c, n
    raise AssertionError('no fault')


def test_absurd_state_stops_the_plant_and_holds_the_last_good_state():
    c, n = fault_by_a_runaway_motor()
    assert 'theta_shoulder_m1' in c.fault and 'absurd' in c.fault and '~/reset' in c.fault
    held = c.sim.x
    assert -FAULT_LIMITS.motor_angle <= held[4] < -0.99 * FAULT_LIMITS.motor_angle
    assert c.state == held[0:2] + (0.0, 0.0) + held[4:8] + (0.0,) * 4
    assert c.applied == (0.0,) * 4
    steps = c.steps
    c.command({'shoulder_m1': 6.0}, 0.0)
    assert not c.step(0.0) and c.sim.x == held and c.steps == steps + 1   # time runs on
    c.configure(dict(c.values, substeps=2), {'substeps'})
    assert c.fault                                                       # only reset clears
    c.reset()
    assert c.fault == '' and c.state == initial_state(Q0, THETA0) and c.applied == (0.0,) * 4
    assert c.step(0.0)


def test_non_finite_state_stops_the_plant():
    """A floor 1e9 N/m stiff 0.18 m above the tip: the first step blows up."""
    c = core(**{'initial.joint_positions': [0.5, 0.0], 'contact.enabled': True,
                'contact.height': -0.3, 'contact.stiffness': 1e9})
    assert not c.step(0.0)
    assert 'non-finite' in c.fault or 'absurd' in c.fault
    assert c.sim.x == initial_state((0.5, 0.0), THETA0)


def test_reset_clears_inputs_and_payload():
    c = core()
    c.set_payload((1.0, 1.0))
    c.set_external_torque((0.3, 0.3))
    c.command({'elbow_m1': 2.0}, 0.0)
    c.step(0.0)
    c.reset()
    assert c.sim.plant.payload == (0.0, 0.0) and c.external == (0.0, 0.0)
    c.step(0.0)
    assert c.applied == (0.0,) * 4


def test_configure_swaps_contact_and_stops_keeping_state_and_payload():
    c = core()
    c.set_payload((0.2, 0.1))
    for _ in range(5):
        c.step(0.0)
    x = c.sim.x
    new = dict(c.values, **{'contact.enabled': True, 'end_stops.margin': 0.3})
    c.configure(new, {'contact.enabled', 'end_stops.margin'})
    assert c.sim.x == x and c.sim.plant.payload == (0.2, 0.1)
    assert c.sim.plant.contact.enabled and c.sim.plant.stop_positions[1] == pytest.approx(2.3)
    new = dict(new, **{'initial.joint_positions': [0.5, 0.5]})
    c.configure(new, {'initial.joint_positions'})
    assert c.sim.x == x                                        # used on the next reset
    c.reset()
    assert c.state[0:2] == (0.5, 0.5)
