"""joint_sim's pure core (vsa_arm_sim.sim_core): inputs, stepping, fault hold, schema.

Pins: the schema's defaults are valid and the model-dependent checks refuse an
initial pose beyond the end stops, end stops too stiff for the RK4 step
(unless more substeps make it fit) and a max_motor_effort below the motor
limit; commands merge by motor name and time out to zero torque once the
state they answer is more than motor_command_timeout * step_rate states old
(counted in published states: no step, no ageing; an answer to an older or
unknown state is ignored), and a new motor_command_timeout resizes that window
at once; lockstep readiness needs every motor to answer
the newest state; the simulated time starts at one period; every numeric input outside
its documented range (or non-finite) is refused by a ValueError naming the
field while the last good value stays; a payload takes effect at the next
step; a non-finite or absurd state stops the plant: the step is undone, the
fault names the state entry, the published state is the last good one with
zero velocities and zero applied torque, time keeps running, nothing but
reset restarts it; configure swaps the contact and stops keeping the state and
payload; the contact force to publish is the largest at the step's RK4 sub-step
ends (0 after a reset).
"""

import math

import pytest

from vsa_arm_control.model import ArmParams
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant, initial_state
from vsa_arm_control.rates import LOOP_RATE_HZ, SIM_SUBSTEPS
from vsa_arm_sim.plant_params import stop_frequency_steps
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
               for r in schema.validate(stiff))       # elbow: omega h = 1.17 > 1 at h = 1 ms
    assert schema.validate(dict(stiff, substeps=2 * SIM_SUBSTEPS)) == []   # h = 0.5 ms
    h = 1.0 / (LOOP_RATE_HZ * SIM_SUBSTEPS)        # the defaults keep the stops below 1
    assert max(stop_frequency_steps(P, JOINT_SIM_SCHEMA['end_stops.stiffness'].default, h)) < 1
    assert JOINT_SIM_SCHEMA['substeps'].problem(0)
    assert 'step_rate' in JOINT_SIM_SCHEMA and 'motor_command_timeout' in JOINT_SIM_SCHEMA


def stepped(c, n=1):
    """n steps, each state published as the node does (stamped with the simulated time)."""
    for _ in range(n):
        assert c.step()
        c.published(c.time_ns)
    return c.applied


def test_commands_merge_and_time_out_in_states_not_wall_time():
    c = core(motor_command_timeout=3.0 / LOOP_RATE_HZ)       # 3 states
    assert c.command_window == 3
    period = round(1e9 / LOOP_RATE_HZ)
    c.published(c.time_ns)
    assert c.time_ns == period                                # never 0 (= unstamped)
    first = c.time_ns
    assert c.command({'shoulder_m1': 1.5}, first) == 0        # answers state 0
    assert stepped(c) == (1.5, 0.0, 0.0, 0.0)
    assert c.command({'elbow_m2': -50.0}, c.time_ns) == 1     # answers state 1
    assert stepped(c, 2) == (1.5, 0.0, 0.0, -6.0)             # saturated at 6 N m
    assert stepped(c) == (0.0, 0.0, 0.0, -6.0)                # state 0 is 3 states old now
    assert stepped(c) == (0.0,) * 4
    for stamp in (first, 12345, 0):                  # too old, never published, unstamped
        with pytest.raises(ValueError, match='answers none of the last 3 motor_states'):
            c.command({'shoulder_m1': 1.0}, stamp)
    assert c.authority.refused == {'shoulder_m1': 3, 'shoulder_m2': 0, 'elbow_m1': 0,
                                   'elbow_m2': 0}         # refusals counted per motor
    assert c.command({'elbow_m1': 0.5}, c.time_ns) == c.state_index
    assert stepped(c) == (0.0, 0.0, 0.5, 0.0)
    # However long the wall time between steps: ages count states only.
    c.published(c.time_ns)                                    # a repeat is the same state
    assert c.state_index == 6 and c.steps == 6


def test_a_new_motor_command_timeout_resizes_the_command_window():
    c = core(motor_command_timeout=3.0 / LOOP_RATE_HZ)
    c.published(c.time_ns)
    c.command({'shoulder_m1': 1.0}, c.time_ns)               # answers state 0
    c.configure(dict(c.values, motor_command_timeout=5.0 / LOOP_RATE_HZ),
                {'motor_command_timeout'})
    assert c.command_window == 5 and c.authority.window == 5
    assert stepped(c, 5) == (1.0, 0.0, 0.0, 0.0)             # state 0 is one of the last 5
    assert stepped(c) == (0.0,) * 4
    c.configure(dict(c.values, motor_command_timeout=1.0 / LOOP_RATE_HZ),
                {'motor_command_timeout'})
    c.published(c.time_ns)
    c.command({'elbow_m1': 1.0}, c.time_ns)
    assert stepped(c) == (0.0, 0.0, 1.0, 0.0)                # only the newest state counts
    assert stepped(c) == (0.0,) * 4
    with pytest.raises(ValueError, match='answers none of the last 1 motor_states'):
        c.command({'elbow_m1': 1.0}, c.time_ns - round(1e9 / LOOP_RATE_HZ))


def test_lockstep_ready_needs_every_motor_to_answer_the_newest_state():
    c = core(lockstep=True)
    c.published(c.time_ns)
    c.command({'shoulder_m1': 1.0, 'shoulder_m2': 1.0, 'elbow_m1': 1.0}, c.time_ns)
    assert not c.ready
    c.command({'elbow_m2': 1.0, 'shoulder_m1': 2.0}, c.time_ns)
    assert c.ready
    old = c.time_ns
    assert stepped(c) == (2.0, 1.0, 1.0, 1.0)
    assert not c.ready
    c.command({m: 3.0 for m in ('shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2')}, old)
    assert not c.ready                    # an answer to the previous state does not count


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
    c.published(c.time_ns)
    apply = (lambda v: c.command(v, c.time_ns)) if setter == 'command' else getattr(c, setter)
    apply(good)
    before = (dict(c._commands), c.external, c.sim.plant.payload)
    with pytest.raises(ValueError, match=field):
        apply(bad)
    assert (dict(c._commands), c.external, c.sim.plant.payload) == before


def test_payload_and_external_torque_take_effect_at_the_next_step():
    c = core(lockstep=True, substeps=2)
    offline = Simulation(ArmPlant(P, payload=(0.3, 0.5)), 1.0 / LOOP_RATE_HZ, 2,
                         initial_state(Q0, THETA0), jit=False)
    c.set_payload((0.3, 0.5))
    c.set_external_torque((0.1, -0.05))
    torques = {'shoulder_m1': 0.9, 'shoulder_m2': 0.4, 'elbow_m1': -0.3, 'elbow_m2': 0.5}
    c.published(c.time_ns)
    for _ in range(50):
        c.command(torques, c.time_ns)
        stepped(c)
    x = offline.run((0.9, 0.4, -0.3, 0.5, 0.1, -0.05), 50)
    assert c.state == x


def fault_by_a_runaway_motor():
    """shoulder_m1 unwinds at full torque: its tendon goes slack, the motor spins past -100 rad."""
    c = core(lockstep=True)
    c.published(c.time_ns)
    for n in range(3000):
        c.command({'shoulder_m1': -6.0, 'shoulder_m2': 0.0, 'elbow_m1': 0.0, 'elbow_m2': 0.0},
                  c.time_ns)
        if not c.step():
            return c, n
        c.published(c.time_ns)
    raise AssertionError('no fault')


def test_absurd_state_stops_the_plant_and_holds_the_last_good_state():
    c, n = fault_by_a_runaway_motor()
    assert 'theta_shoulder_m1' in c.fault and 'absurd' in c.fault and '~/reset' in c.fault
    held = c.sim.x
    assert -FAULT_LIMITS.motor_angle <= held[4] < -0.99 * FAULT_LIMITS.motor_angle
    assert c.state == held[0:2] + (0.0, 0.0) + held[4:8] + (0.0,) * 4
    assert c.applied == (0.0,) * 4
    steps = c.steps
    c.published(c.time_ns)
    c.command({'shoulder_m1': 6.0}, c.time_ns)
    assert not c.step() and c.sim.x == held and c.steps == steps + 1   # time runs on
    c.configure(dict(c.values, substeps=2), {'substeps'})
    assert c.fault                                                       # only reset clears
    c.reset()
    assert c.fault == '' and c.state == initial_state(Q0, THETA0) and c.applied == (0.0,) * 4
    assert c.step()


def test_non_finite_state_stops_the_plant():
    """A floor 1e9 N/m stiff 0.18 m above the tip: the first step blows up."""
    c = core(**{'initial.joint_positions': [0.5, 0.0], 'contact.enabled': True,
                'contact.height': -0.3, 'contact.stiffness': 1e9})
    assert not c.step()
    assert 'non-finite' in c.fault or 'absurd' in c.fault
    assert c.sim.x == initial_state((0.5, 0.0), THETA0)


def test_reset_clears_inputs_and_payload():
    c = core()
    c.set_payload((1.0, 1.0))
    c.set_external_torque((0.3, 0.3))
    c.published(c.time_ns)
    c.command({'elbow_m1': 2.0}, c.time_ns)
    c.step()
    c.reset()
    assert c.sim.plant.payload == (0.0, 0.0) and c.external == (0.0, 0.0)
    c.step()
    assert c.applied == (0.0,) * 4


def test_configure_swaps_contact_and_stops_keeping_state_and_payload():
    c = core()
    c.set_payload((0.2, 0.1))
    for _ in range(5):
        c.step()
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


def test_contact_force_is_the_largest_at_the_substep_ends():
    drop = {'initial.joint_positions': [0.9, -0.9],
            'initial.motor_positions': [0.2, 0.2, 0.5, 0.5], 'contact.enabled': True,
            'contact.height': -0.45, 'contact.stiffness': 1e5,
            'contact.damping': 0.0, 'substeps': 4}
    c = core(**{k.replace('.', '__'): v for k, v in drop.items()})
    fine = Simulation(c.sim.plant, 1.0 / LOOP_RATE_HZ / 4, 1, c.sim.x, jit=False)
    peaks, ends = [], []
    for _ in range(60):                  # no commands: zero torque, the tip drops on the floor
        c.step()
        forces = [c.sim.plant.outputs(fine.step((0.0,) * 6)).contact_force[1] for _ in range(4)]
        assert c.state == fine.x
        assert c.contact_force() == (0.0, max(forces))
        peaks.append(max(forces))
        ends.append(forces[-1])
    assert max(ends) > 0.0 and max(peaks) > max(ends)      # the peak fell between step ends
    c.reset()
    assert c.contact_force() == c.outputs().contact_force
