"""joint_sim's logic without ROS (pure): parameters, inputs, stepping, the fault hold.

``JOINT_SIM_SCHEMA`` is the node's parameter table (names, ranges, units);
``sim_schema(params)`` adds the checks that need the arm model. ``SimCore``
owns the Simulation and everything the node would otherwise decide:

* inputs, each validated against its documented physical range (a value
  outside is refused like NaN, by a ValueError naming the field):
  motor commands |tau_M| <= max_motor_effort [N m] (the plant saturates at
  model.actuator.motor_torque_limit; the allowance above it is for
  controllers whose clamp exceeds the limit, 1e308 is refused), external
  torque |tau| <= max_external_torque [N m] per joint, payload
  0 <= m <= max_payload [kg] per point mass;
* command authority and age: a command carries the stamp of the motor
  state it answers (``published`` tells the core each stamp the node sent);
  it is accepted only if it answers one of the last ``command_window`` =
  motor_command_timeout * step_rate states (vsa_arm_control.authority.
  CommandAuthority counts the refusals per motor: an unstamped, invented or
  stale stamp); a command naming no motor is refused. Its age is counted in
  states, not wall time: free-running, a motor whose last command answers
  none of the last ``command_window`` states gets zero torque (a disabled
  drive). So a starved machine that stalls the whole suite ages nothing,
  while a controller that falls behind the plant goes stale. Commands merge
  by motor name. Lockstep, ``ready`` says when every motor has answered the
  newest state;
* stepping with the fault hold: a step that ends in a non-finite or absurd
  state (FAULT_LIMITS) is undone, the plant stops, ``fault`` says why and the
  published state is the last good one with zero velocities and zero applied
  torque; time keeps running (so /clock and the loop stay alive). Only
  ``reset`` restarts the plant: the initial state, no payload, no external
  torque, no commands, no fault.

The simulated time is ``time_ns``: one period after n steps plus one, never
reset; the initial state is at one period, not 0 (a zero stamp reads as
"unstamped" in ROS and in the PIDs).
"""

from dataclasses import dataclass
import math

from vsa_arm_control.authority import CommandAuthority
from vsa_arm_control.parameters import Param, Schema
from vsa_arm_control.rates import LOOP_RATE_HZ, SIM_SUBSTEPS
from .integrator import Simulation
from .plant import MOTORS, NO_PAYLOAD, STATE_NAMES, ArmPlant, ContactParams, EndStopParams, \
    initial_state
from .plant_params import stop_frequency_steps

_STOPS = EndStopParams()
_CONTACT = ContactParams()
# omega h above this for an end stop (RK4 step h = 1 / (step_rate substeps)) is refused.
# RK4 goes unstable at 2.8 undamped; the stop's damper (c p / M grows with the impact
# speed) makes it earlier: at omega h = 1.5 and c = 0.06 k a 100 rad/s impact already
# gains energy, at the defaults (0.52, 0.67) 150 rad/s is still accurate.
MAX_STOP_FREQUENCY_STEPS = 1.0

JOINT_SIM_SCHEMA = Schema([
    Param('step_rate', LOOP_RATE_HZ, 'simulation steps per second; each advances 1/step_rate s',
          'Hz', low=1.0, high=20000.0, read_only=True),
    Param('substeps', SIM_SUBSTEPS, 'RK4 sub-steps per simulation step (more for a stiff '
          'contact)', '',
          low=1, high=1000),
    Param('motor_command_timeout', 0.25, 'a motor command answering a state more than this '
          'much simulated time old is dropped (zero torque, a disabled drive); free-running '
          'only', 's', low=1e-3, high=3600.0),
    Param('lockstep', False, 'step once per full set of motor commands instead of on a wall '
          'timer', read_only=True),
    Param('use_numba', False, 'compile the RK4 step with numba when installed: ~4x faster '
          'steps, but ~1 s more start-up and ~100 MB per process (the plain step costs ~1 % '
          'of a core at 500 Hz); VSA_ARM_JIT=off still disables it', read_only=True),
    Param('lockstep_republish_period', 0.2, 'lockstep: republish the unchanged state after '
          'this long without a step', 's', low=1e-3, high=60.0, read_only=True),
    Param('publish_clock', False, 'publish the simulated time on /clock and stamp with it',
          read_only=True),
    Param('initial.joint_positions', [0.0, 0.0], 'joint angles q (shoulder, elbow) at start '
          'and on ~/reset', 'rad', length=2, low=-math.pi, high=math.pi),
    Param('initial.motor_positions', [0.0, 0.0, 0.0, 0.0], 'motor angles theta (motors '
          'order) at start and on ~/reset', 'rad', length=4, low=-100.0, high=100.0),
    Param('contact.enabled', _CONTACT.enabled, 'a frictionless floor under the tip '
          '(spring-damper, pushes only)'),
    Param('contact.height', _CONTACT.height, 'floor height y, shoulder axis at 0, up positive '
          '(hanging tip at -0.55 m)', 'm', low=-10.0, high=10.0),
    Param('contact.stiffness', _CONTACT.stiffness, 'floor normal stiffness k', 'N/m',
          low=0.0, low_open=True, high=1e9),
    Param('contact.damping', _CONTACT.damping, 'Hunt-Crossley damping c: damper force '
          'c * depth * depth rate', 'N s/m^2', low=0.0, high=1e9),
    Param('end_stops.margin', _STOPS.margin, 'mechanical end stops this far beyond '
          'model.limits (lower - margin, upper + margin)', 'rad', low=0.0, high=1.0),
    Param('end_stops.stiffness', list(_STOPS.stiffness), 'end-stop stiffness k per joint '
          '(shoulder, elbow); sqrt(k / M_min) times the RK4 step must stay below '
          f'{MAX_STOP_FREQUENCY_STEPS:g} (more substeps allow stiffer stops)', 'N m/rad',
          length=2, low=0.0, low_open=True, high=1e7),
    Param('end_stops.damping', list(_STOPS.damping), 'end-stop Hunt-Crossley damping c per '
          'joint: torque p (k + c p\') on the penetration p', 'N m s/rad^2', length=2,
          low=0.0, high=1e6),
    Param('max_motor_effort', 60.0, 'largest motor_command effort magnitude accepted (10 x '
          'the default motor torque limit; the plant saturates at the limit)', 'N m',
          low=0.0, low_open=True, high=1e4),
    Param('max_external_torque', 50.0, 'largest external_torque magnitude accepted per joint '
          '(4 x the 12 N m a saturated motor holds through its tendon)', 'N m', low=0.0,
          low_open=True, high=1e4),
    Param('max_payload', 5.0, 'largest point mass accepted on the payload topic', 'kg',
          low=0.0, high=100.0),
])


def sim_schema(params) -> Schema:
    """JOINT_SIM_SCHEMA with the checks that need the arm model ``params``."""
    stops = EndStopParams()

    def checks(values):
        errors = []
        margin = values.get('end_stops.margin', stops.margin)
        lo = [v - margin for v in params.limits.lower]
        hi = [v + margin for v in params.limits.upper]
        q0 = values.get('initial.joint_positions', [0.0, 0.0])
        if not all(a <= q <= b for a, q, b in zip(lo, q0, hi)):
            errors.append(f'initial.joint_positions: must lie within the end stops '
                          f'{[round(v, 6) for v in lo]} .. {[round(v, 6) for v in hi]} rad, '
                          f'got {list(q0)}')
        h = 1.0 / (values.get('step_rate', LOOP_RATE_HZ) * values.get('substeps', SIM_SUBSTEPS))
        steps = stop_frequency_steps(params, values.get('end_stops.stiffness', stops.stiffness), h)
        if max(steps) > MAX_STOP_FREQUENCY_STEPS:
            errors.append(f'end_stops.stiffness: sqrt(k / M_min) h = '
                          f'{", ".join(f"{v:.2f}" for v in steps)} (shoulder, elbow) at the RK4 '
                          f'step h = {h:.3g} s exceeds {MAX_STOP_FREQUENCY_STEPS:g}: softer stops '
                          f'or more substeps')
        limit = params.actuator.motor_torque_limit
        if values.get('max_motor_effort', limit) < limit:
            errors.append(f'max_motor_effort: must be >= model.actuator.motor_torque_limit '
                          f'({limit:g} N m), got {values["max_motor_effort"]:g}')
        return errors
    return JOINT_SIM_SCHEMA + Schema([], [checks])


@dataclass(frozen=True)
class FaultLimits:
    """A state outside these is absurd: the plant stops (besides any non-finite entry)."""

    stop_overtravel: float = 0.5     # rad past an end stop (the stop gave way)
    joint_rate: float = 1000.0       # rad/s, |q'|
    motor_rate: float = 1000.0       # rad/s, |theta'| (the unloaded motor tops out at 300)
    motor_angle: float = 100.0       # rad, |theta| (2 m of tendon at Rs = 0.02 m)


FAULT_LIMITS = FaultLimits()


class SimCore:
    """The simulated arm with joint_sim's input rules and fault hold (see the module doc)."""

    def __init__(self, params, values: dict, jit=None):
        self.params = params
        self.lockstep = bool(values['lockstep'])
        self.step_rate = float(values['step_rate'])
        self.steps = 0                       # simulated time: see time_ns, never reset
        self.sim = Simulation(self._plant(values, NO_PAYLOAD), 1.0 / self.step_rate,
                              values['substeps'], self._initial(values), jit=jit,
                              contact_peak=True)
        self.authority = CommandAuthority(MOTORS)
        self._set_values(values)
        self._clear_inputs()

    @property
    def time_ns(self) -> int:
        """Simulated time [ns] of the present state: (steps + 1) periods."""
        return round((self.steps + 1) * 1e9 / self.step_rate)

    @property
    def command_window(self) -> int:
        """How many of the newest states a command may answer and still be in force."""
        return self._window

    # --- configuration ---------------------------------------------------------

    @staticmethod
    def _initial(values):
        return initial_state(values['initial.joint_positions'], values['initial.motor_positions'])

    def _plant(self, values, payload):
        contact = ContactParams(*(values[f'contact.{n}'] for n in
                                  ('enabled', 'height', 'stiffness', 'damping')))
        stops = EndStopParams(True, values['end_stops.margin'],
                              tuple(values['end_stops.stiffness']),
                              tuple(values['end_stops.damping']))
        plant = ArmPlant(self.params, contact, stops, payload)
        lo1, hi1, lo2, hi2 = plant.stop_positions
        extra = FAULT_LIMITS.stop_overtravel
        self._joint_box = (lo1 - extra, hi1 + extra, lo2 - extra, hi2 + extra)
        return plant

    def _set_values(self, values):
        self.values = dict(values)
        self._max_effort = values['max_motor_effort']
        self._window = max(1, round(values['motor_command_timeout'] * self.step_rate))
        self.authority.window = self._window

    def configure(self, values: dict, changed=()):
        """Apply a validated parameter set; ``changed``: the names that changed."""
        self._set_values(values)
        self.sim.substeps = int(values['substeps'])
        if any(n.startswith('initial.') for n in changed):
            self.sim.x0 = self._initial(values)          # takes effect on reset
        if any(n.startswith(('contact.', 'end_stops.')) for n in changed):
            self.sim.set_plant(self._plant(values, self.sim.plant.payload))

    # --- inputs ----------------------------------------------------------------

    def published(self, stamp_ns: int):
        """The node published the present state stamped ``stamp_ns`` (a repeat of the
        newest stamp is the same state)."""
        self.authority.published(stamp_ns)

    @property
    def state_index(self) -> int:
        """Index of the newest state published (-1 before the first)."""
        return self.authority.state_index

    def command(self, efforts: dict, stamp_ns: int = 0):
        """Motor torques {motor: tau_M [N m]} answering the state stamped ``stamp_ns``.
        Returns the index of that state; ValueError when out of range, naming no motor
        or answering none of the last ``command_window`` states (refused and counted)."""
        if not efforts:
            raise ValueError('motor_command.name: no motor named; expected a subset of '
                             f'{", ".join(MOTORS)}')
        limit = self._max_effort
        for v in efforts.values():
            if not abs(v) <= limit:
                bad = {m: v for m, v in efforts.items() if not abs(v) <= limit}
                raise ValueError(f'motor_command.effort: {bad} outside [-{limit:g}, {limit:g}] '
                                 f'N m (max_motor_effort)')
        index = self.authority.index_of(stamp_ns)
        if index is None:
            raise ValueError(self.authority.judge(list(efforts), stamp_ns))
        for name, effort in efforts.items():
            self._commands[name] = (float(effort), index)
        if self.lockstep and index == self.authority.state_index:
            self._fresh.update(efforts)
        return index

    @property
    def ready(self) -> bool:
        """Lockstep: every motor has answered the newest state."""
        return len(self._fresh) == len(MOTORS)

    def set_external_torque(self, values):
        """Disturbance torque per joint [N m], in force until the next one."""
        self.external = self._checked('external_torque.data', values, 'N m',
                                      -self.values['max_external_torque'],
                                      self.values['max_external_torque'])

    def set_payload(self, values):
        """Point masses [kg] at the upper-arm tip (elbow) and forearm tip, from the next step."""
        masses = self._checked('payload.data', values, 'kg', 0.0, self.values['max_payload'])
        self.sim.set_payload(masses)

    @staticmethod
    def _checked(field, values, unit, low, high):
        v = [float(e) for e in values]
        if len(v) != 2 or not all(low <= e <= high for e in v):
            raise ValueError(f'{field}: must be 2 values (shoulder, elbow / upper-arm tip, '
                             f'forearm tip) in [{low:g}, {high:g}] {unit}, got {v}')
        return tuple(v)

    def _motor_torques(self):
        # lockstep: in force until the next; free-running: while it answers a recent state
        oldest = -math.inf if self.lockstep else self.authority.state_index - self._window
        # (tau_M, index of the state it answers) per motor, None before the first
        return tuple([c[0] if c is not None and c[1] > oldest else 0.0
                      for c in map(self._commands.get, MOTORS)])

    # --- stepping --------------------------------------------------------------

    def step(self) -> bool:
        """Advance one step (1/step_rate s); False when the plant is stopped by a fault."""
        torques = self._motor_torques()
        self.steps += 1
        self._fresh.clear()
        if self.fault:
            return False
        before = self.sim.x
        x = self.sim.step(torques + self.external)
        problem = self._state_problem(x)
        if problem is None:
            self.applied = self.sim.plant.saturate(torques)
            return True
        self.sim.x = before
        self.fault = (f'plant stopped at t = {self.time_ns * 1e-9:.3f} s: {problem}; '
                      f'holding the last good state, ~/reset restarts it')
        self.applied = (0.0, 0.0, 0.0, 0.0)
        return False

    def _state_problem(self, x):
        q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4 = x
        lo1, hi1, lo2, hi2 = self._joint_box
        lim = FAULT_LIMITS
        w, v, th = lim.joint_rate, lim.motor_rate, lim.motor_angle
        if (lo1 <= q1 <= hi1 and lo2 <= q2 <= hi2 and -w <= w1 <= w and -w <= w2 <= w
                and -th <= t1 <= th and -th <= t2 <= th and -th <= t3 <= th and -th <= t4 <= th
                and -v <= v1 <= v and -v <= v2 <= v and -v <= v3 <= v and -v <= v4 <= v):
            return None
        bounds = [(lo1, hi1), (lo2, hi2)] + [(-w, w)] * 2 + [(-th, th)] * 4 + [(-v, v)] * 4
        for name, value, (low, high) in zip(STATE_NAMES, x, bounds):
            unit = 'rad/s' if name.startswith('d') else 'rad'
            if not math.isfinite(value):
                return f'non-finite {name} = {value}'
            if not low <= value <= high:
                return f'absurd {name} = {value:.6g} {unit} (allowed [{low:.6g}, {high:.6g}])'
        return 'absurd state'    # unreachable: one entry failed above

    @property
    def state(self) -> tuple:
        """The state to publish: the plant's, or while faulted the held one, q' = theta' = 0."""
        x = self.sim.x
        if self.fault:
            return x[0:2] + (0.0, 0.0) + x[4:8] + (0.0, 0.0, 0.0, 0.0)
        return x

    def outputs(self):
        """PlantOutputs of ``state``."""
        return self.sim.plant.outputs(self.state)

    def joint_torque(self):
        """``outputs().joint_torque`` alone: tau_E per joint [N m] of ``state``."""
        return self.sim.plant.joint_torques(self.state)

    def contact_force(self, outputs=None):
        """(F_x, F_y) [N] to publish: F_y the largest over the last step's RK4 sub-steps
        and the present state (a ~6 ms impact is not sampled at the step rate);
        ``outputs``: those of ``state``, if already computed."""
        fx, fy = (outputs or self.outputs()).contact_force
        return (fx, fy) if self.fault else (fx, max(fy, self.sim.peak_contact_force))

    def _clear_inputs(self):
        self._commands = {}           # motor -> (tau_M [N m], index of the state it answers)
        self._fresh = set()           # lockstep: motors that answered the newest state
        self.external = (0.0, 0.0)
        self.applied = (0.0, 0.0, 0.0, 0.0)
        self.fault = ''

    def reset(self):
        """The initial state, no payload, external torque, commands or fault."""
        self.sim.set_payload(NO_PAYLOAD)
        self.sim.reset()
        self.authority.clear()          # answers to states before the reset are refused
        self._clear_inputs()
