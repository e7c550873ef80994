"""The decoupler's settings (pure): its parameter schema, the config it yields, its input ranges.

``CONFIG_SCHEMA`` holds the control law's parameters (docs/parameters.md),
``DecouplerConfig.from_values`` turns a validated set into the config the
Decoupler takes, ``INPUT_RANGES`` is the physical range of each field the
decoupler node reads (vsa_arm_control.inputs; docs/faults.md).
"""

from dataclasses import dataclass, field, fields

from .collision import REACTIONS, CollisionConfig
from .inputs import JOINT_ANGLE, JOINT_RATE, JOINT_SETPOINT_RATE, JOINT_TORQUE, MOTOR_ANGLE, \
    Bound
from .model import ArmParams
from .parameters import Param, Schema
from .trajectory import Limits

POLICIES = ('nearest', 'reject')
_COLLISION = CollisionConfig()
_ARM = ArmParams()

# {topic: {field: Bound}}: joint_setpoint positions are judged against model.limits too
# (Decoupler.setpoint_rejection), stiffness_setpoint through the <joint>.stiffness parameters.
INPUT_RANGES = {
    'joint_setpoint': {'position': Bound(min(_ARM.limits.lower), max(_ARM.limits.upper), 'rad',
                                         'model.limits, the joint limits'),
                       'velocity': JOINT_SETPOINT_RATE},
    'stiffness_setpoint': {'data': Bound(round(_ARM.stiffness_min, 3),
                                         round(_ARM.stiffness_max, 3), 'N m/rad',
                                         'eq. 12 over 0 <= theta1 + theta2 <= theta_sum_max '
                                         '(the <joint>.stiffness range); NaN = keep')},
    'joint_states': {'position': JOINT_ANGLE, 'velocity': JOINT_RATE, 'effort': JOINT_TORQUE},
    'motor_states': {'position': MOTOR_ANGLE},
}

_LIMITS = Limits()
CONFIG_SCHEMA = Schema([
    Param('gravity_compensation', True, 'feed the 2-link gravity torque forward (eq. 15 load)'),
    Param('inertia_feedforward', True,
          'feed the reference acceleration forward through M(q) and the Coriolis terms'),
    Param('stiffness_policy', 'nearest',
          'a K_d the present load makes infeasible: nearest (moved into the feasible '
          'interval, reported) or reject (the parameter set is refused)', choices=POLICIES),
    Param('damping_ratio', 0.7, 'joint damping ratio the impedance law aims for', low=0.0,
          high=1.5),
    Param('motor_bandwidth', 98.0, 'bandwidth of the motor position loops the damping '
          'injection acts through (bounds the damping of a link mode near it)', 'rad/s',
          low=1.0, high=5000.0),
    Param('load_integral_time', 0.25, 'integral time T_I of the load estimate; 0 = off', 's',
          low=0.0, high=100.0),
    Param('load_integral_limit', 3.0, 'clamp of the integral load estimate', 'N m',
          low=0.0, high=50.0),
    Param('min_tension', 3.0, 'tension each tendon keeps at the commanded equilibrium', 'N',
          low=0.0, high=200.0),
    Param('stiffness_relax_rate', 0.5, 'rate at which a stiffness raised above K_d for the '
          'load is given back once no longer needed', 'N m/rad/s', low=0.001, high=1000.0),
    Param('feedforward_filter_time', 0.02, 'low-pass time constant of the inertial '
          'feed-forward torque (the motors need not chase jerk steps)', 's', low=0.0,
          high=1.0),
    Param('deflection_budget', 0.1, 'largest spring deflection M a / K the reference '
          'acceleration may ask (lowers the acceleration limit of a soft joint)', 'rad',
          low=0.001, high=1.0),
    Param('jerk_time', 0.1, 'the reference jerk is limited to deflection_budget K / '
          '(M jerk_time): how fast the feed-forward deflection may build', 's',
          low=0.001, high=10.0),
    Param('torque_margin', 0.1, 'spring torque kept free for feedback when choosing the '
          'feasible stiffness', 'N m', low=0.0, high=20.0),
    Param('yield_time', 0.2, 'a push the motors cannot hold is given way to (the reference '
          'slips with the arm); the torque resisted falls from what the motors hold to what '
          'keeps both tendons taut with this time constant; 0 = at once', 's', low=0.0,
          high=100.0),
    Param('motor_torque_reserve', 0.3, 'fraction of the motor torque limit kept for motion '
          '(the rest may hold spring tension)', low=0.0, high=0.9),
    Param('motor_acceleration_limit', 0.0, 'the most the drives let a motor target '
          'accelerate (the hardware bridge\'s limits.acceleration in position mode); the '
          'damping asks at most motor_torque_reserve of it (or of the motor torque limit over '
          'the motor inertia, if lower); 0 = no such limit', 'rad/s^2', low=0.0, high=1e4),
    Param('trajectory.max_velocity', list(_LIMITS.velocity), 'joint velocity limits',
          'rad/s', low=0.01, high=20.0, length=2),
    Param('trajectory.max_acceleration', list(_LIMITS.acceleration),
          'joint acceleration limits', 'rad/s^2', low=0.1, high=500.0, length=2),
    Param('trajectory.max_jerk', list(_LIMITS.jerk), 'joint jerk limits', 'rad/s^3',
          low=1.0, high=1.0e5, length=2),
    Param('trajectory.max_stiffness_rate', list(_LIMITS.stiffness_rate),
          'stiffness rate limits', 'N m/rad/s', low=0.01, high=1000.0, length=2),
    Param('trajectory.max_stiffness_acceleration', list(_LIMITS.stiffness_acceleration),
          'stiffness acceleration limits', 'N m/rad/s^2', low=0.1, high=1.0e4, length=2),
    Param('trajectory.max_stiffness_jerk', list(_LIMITS.stiffness_jerk),
          'stiffness jerk limits', 'N m/rad/s^3', low=1.0, high=1.0e6, length=2),
    Param('setpoint_timeout', 0.0, 'time without a joint_setpoint before the reference holds '
          'where it is; 0 = setpoints latch', 's', low=0.0, high=3600.0),
    Param('collision.reaction', _COLLISION.reaction, 'what a detected collision does until '
          're-armed (decoupler/rearm or the release): soften (the softest feasible stiffness), '
          'retract (soften, and each pushed joint backs off collision.retract_distance along '
          'the push), hold (the reference freezes at the measured position), halt (hold and '
          'refuse setpoints until decoupler/rearm), none (report only)', choices=REACTIONS),
    Param('collision.retract_distance', _COLLISION.retract_distance, 'retract: how far each '
          'joint pushed beyond half its threshold backs off from where it was at the event',
          'rad', low=0.0, low_open=True, high=0.5),
    Param('collision.threshold', list(_COLLISION.threshold), 'external torque estimate '
          '(momentum observer on q, q\', tau_E) above which a joint detects a collision',
          'N m', low=0.0, low_open=True, high=1000.0, length=2),
    Param('collision.debounce', _COLLISION.debounce, 'time the estimate must stay above the '
          'threshold', 's', low=0.0, high=1.0),
    Param('collision.release_time', _COLLISION.release_time, 'time below half the threshold '
          'after which the reaction ends by itself; 0 = on decoupler/rearm only (a halt always '
          'waits for decoupler/rearm)', 's', low=0.0, high=3600.0),
    Param('collision.observer_gain', _COLLISION.observer_gain, 'momentum observer gain K_O: '
          'the estimate follows the external torque with time constant 1/K_O (stable for '
          'K_O / update_rate < 2)', '1/s', low=0.0, low_open=True, high=2000.0),
])


@dataclass(frozen=True)
class DecouplerConfig:
    """Settings of the decoupler, one field per CONFIG_SCHEMA parameter (SI)."""

    gravity_compensation: bool = True
    inertia_feedforward: bool = True
    stiffness_policy: str = 'nearest'
    damping_ratio: float = 0.7
    motor_bandwidth: float = 98.0          # rad/s
    load_integral_time: float = 0.25       # s, 0 = off
    load_integral_limit: float = 3.0       # N m
    min_tension: float = 3.0               # N
    torque_margin: float = 0.1             # N m
    feedforward_filter_time: float = 0.02  # s
    stiffness_relax_rate: float = 0.5      # N m/rad/s
    deflection_budget: float = 0.1         # rad
    jerk_time: float = 0.1                 # s
    motor_torque_reserve: float = 0.3      # fraction of the motor torque limit
    motor_acceleration_limit: float = 0.0  # rad/s^2, the drives' target limit; 0 = none
    yield_time: float = 0.2                # s
    limits: Limits = field(default_factory=Limits)
    setpoint_timeout: float = 0.0          # s, 0 = latch
    collision: CollisionConfig = field(default_factory=CollisionConfig)

    @classmethod
    def from_values(cls, values: dict) -> 'DecouplerConfig':
        """From {parameter name: value} of CONFIG_SCHEMA (missing names: defaults)."""
        v = {**CONFIG_SCHEMA.defaults(), **values}
        problems = CONFIG_SCHEMA.validate(v)
        if problems:
            raise ValueError('; '.join(problems))
        t = 'trajectory.max_'
        limits = Limits(*(tuple(v[t + name]) for name in (
            'velocity', 'acceleration', 'jerk', 'stiffness_rate', 'stiffness_acceleration',
            'stiffness_jerk')))
        c = 'collision.'
        collision = CollisionConfig(
            threshold=tuple(v[c + 'threshold']), debounce=v[c + 'debounce'],
            release_time=v[c + 'release_time'], reaction=v[c + 'reaction'],
            observer_gain=v[c + 'observer_gain'], retract_distance=v[c + 'retract_distance'])
        plain = {f.name: v[f.name] for f in fields(cls) if f.name not in ('limits', 'collision')}
        return cls(limits=limits, collision=collision, **plain)
