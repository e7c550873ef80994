"""Motor position PID with anti-windup (pure, no rclpy; dt is an argument).

The control law, one sample of length dt [s] (k = this sample):

    e_k   = theta_d - theta                                  error [rad]
    P_k   = p e_k                              |e_k| <= e_max  [N m]
          = sign(e_k) d sqrt(v0^2 + 2 a (|e_k| - e_max))  beyond, v0 = p e_max / d
    D_k   = -d v_k                                           [N m]
    F_k   = k_v theta_dot_d + tau_ff                         feed-forward [N m]: velocity, and
                                                             the setpoint's torque (motor_setpoint
                                                             effort: spring load, inertia)
    u*_k  = P_k + I_k + D_k + F_k                            unsaturated output [N m]
    u_k   = clamp(u*_k, u_min, u_max)                        output, the motor torque [N m]
    I_k+1 = clamp(I_k + i e_k dt + AW_k, i_min, i_max)       integral term [N m]

* Beyond e_max = proportional_error_limit the P term stops growing linearly:
  a large error (the motor dragged away by its spring) is closed at the speed
  sqrt(v0^2 + 2 a (|e| - e_max)) (with the D term, P asks d times that
  velocity), from which the motor brakes at a = braking_deceleration to v0 =
  p e_max / d by the time it is e_max from its target (the "square-root
  controller" of drives), instead of a saturated bang-bang that overshoots
  (with the spring and the link behind it, such overshoots can sustain an
  oscillation). a = 0 (or d = 0): the error is only clamped, closing at v0.
  The planned motion comes as velocity feed-forward.
* Derivative on measurement: v_k is the measured velocity when given, else
  the first-order filtered difference of theta (backward Euler, time
  constant tau):  v_k = v_k-1 + dt/(tau + dt) ((theta_k - theta_k-1)/dt - v_k-1).
  A setpoint step therefore never kicks the D term. The damping on the
  velocity error, d (theta_dot_d - theta_dot), is recovered with k_v = d.
* The integrator state is the integral *term* I [N m] (as control_toolbox),
  so changing i at runtime does not bump the output; the integral clamp
  [i_min, i_max] bounds that term.
* Anti-windup AW_k (Astrom & Hagglund, Advanced PID Control, 2006, "windup"):
    none                     AW = 0 (only the integral clamp bounds I);
    back_calculation         AW = min(dt / T_t, 1) (u_k - u*_k), T_t the tracking
                             time constant (0 = automatic: sqrt(d/i), or p/i
                             without d, as control_toolbox); the min() keeps
                             the correction from overshooting when dt > T_t;
    conditional_integration  the i e dt step is skipped while the output is
                             saturated and e pushes further into saturation.
* Bad input (dt <= 0, non-finite dt, setpoint, measurement or velocity):
  the update is refused, the last output and all state are kept, and
  ``rejected`` says why (control_toolbox returns NaN or throws instead).

Where this goes beyond control_toolbox's Pid: derivative on measurement with
a filter, velocity feed-forward, validated gains with a reason, refusal
(not NaN) on bad input, bumpless reset, and the terms of every sample kept.
"""

from dataclasses import dataclass, fields, replace
import math
import numbers
from typing import NamedTuple, Optional

from .parameters import Param, Schema

ANTIWINDUP_STRATEGIES = ('none', 'back_calculation', 'conditional_integration')


@dataclass(frozen=True)
class Gains:
    """PID gains and limits for one motor, SI at the gearbox output shaft.

    Defaults for the default arm (J = 0.0626 kg m^2, D_m = 0.02 N m s/rad,
    6 N m torque limit) at the 500 Hz loop: the PD part places its poles near
    omega_m = sqrt(p / J) = 98 rad/s with zeta = (d + D_m) / (2 sqrt(J p))
    = 1.3 (the decoupler's motor_bandwidth assumes 98); the spring load and
    the motor's inertia come as feed-forward torque in the setpoint, so the
    integral only trims model error (zero at i / p = 1 rad/s). Conditional
    integration, because back calculation drains the integrator while the P
    term alone saturates the output.
    """

    p: float = 600.0                 # N m/rad
    i: float = 800.0                 # N m/(rad s)
    d: float = 16.0                  # N m s/rad, on the measured velocity
    i_clamp_max: float = 2.0         # N m, upper bound of the integral term
    i_clamp_min: float = -2.0        # N m, lower bound of the integral term
    u_clamp_max: float = 6.0         # N m, output (motor torque) upper limit
    u_clamp_min: float = -6.0        # N m, output (motor torque) lower limit
    antiwindup_strategy: str = 'conditional_integration'
    tracking_time_constant: float = 0.0   # s, back_calculation T_t; 0 = automatic
    derivative_filter_tau: float = 0.002  # s, filter on the differenced position
    velocity_feedforward: float = 16.0    # N m s/rad, k_v on theta_dot_d (= d)
    proportional_error_limit: float = 0.05  # rad, end of the linear P range; 0 = none
    braking_deceleration: float = 40.0    # rad/s^2, a of the closing speed beyond it

    def validate(self) -> None:
        """Raise ValueError with every reason these gains are unusable."""
        problems = gains_errors(self)
        if problems:
            raise ValueError('; '.join(problems))

    def effective_tracking_time_constant(self) -> float:
        """T_t [s] used by back_calculation (the automatic rule when 0; inf without i)."""
        if self.tracking_time_constant > 0.0:
            return self.tracking_time_constant
        if self.i <= 0.0:
            return math.inf
        if self.d > 0.0:
            return math.sqrt(self.d / self.i)
        if self.p > 0.0:
            return self.p / self.i
        return math.inf


def _is_number(value) -> bool:
    if type(value) is float:        # the per-sample case: skip the slower ABC check
        return math.isfinite(value)
    return isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and math.isfinite(value)


def _gains_params():
    g = Gains()
    nonneg = dict(low=0.0)
    return [
        Param('p', g.p, 'proportional gain', 'N m/rad', high=1.0e5, **nonneg),
        Param('i', g.i, 'integral gain; 0 = no integral term', 'N m/(rad s)', high=1.0e6,
              **nonneg),
        Param('d', g.d, 'derivative gain on the measured velocity', 'N m s/rad', high=1.0e4,
              **nonneg),
        Param('i_clamp_max', g.i_clamp_max, 'upper bound of the integral term', 'N m',
              low=0.0, high=1.0e3),
        Param('i_clamp_min', g.i_clamp_min, 'lower bound of the integral term', 'N m',
              low=-1.0e3, high=0.0),
        Param('u_clamp_max', g.u_clamp_max, 'output (motor torque) upper limit', 'N m',
              low=0.0, high=1.0e3),
        Param('u_clamp_min', g.u_clamp_min, 'output (motor torque) lower limit', 'N m',
              low=-1.0e3, high=0.0),
        Param('antiwindup_strategy', g.antiwindup_strategy, 'anti-windup strategy',
              choices=ANTIWINDUP_STRATEGIES),
        Param('tracking_time_constant', g.tracking_time_constant,
              'back_calculation tracking time constant; 0 = sqrt(d/i), or p/i without d', 's',
              high=1.0e3, **nonneg),
        Param('derivative_filter_tau', g.derivative_filter_tau,
              'filter on the differenced position when motor_states has no velocity; 0 = none',
              's', high=10.0, **nonneg),
        Param('velocity_feedforward', g.velocity_feedforward,
              'torque per setpoint velocity; = d makes the D term act on the velocity error',
              'N m s/rad', high=1.0e4, **nonneg),
        Param('proportional_error_limit', g.proportional_error_limit,
              'end of the linear range of the P term: a larger error is closed at a speed the '
              'motor brakes from at braking_deceleration, not with a bang-bang overshoot; '
              '0 = linear everywhere', 'rad', high=100.0, **nonneg),
        Param('braking_deceleration', g.braking_deceleration,
              'deceleration the closing speed of a large error allows for (about half the '
              'torque limit over the motor inertia); 0 = the error is clamped at '
              'proportional_error_limit', 'rad/s^2', high=1.0e5, **nonneg),
    ]


def proportional_term(g: Gains, error: float) -> float:
    """P [N m] for an error [rad]: linear to proportional_error_limit, then d times the
    closing speed the motor can brake from at braking_deceleration (or clamped)."""
    limit = g.proportional_error_limit
    if limit <= 0.0 or abs(error) <= limit:
        return g.p * error
    if g.braking_deceleration <= 0.0 or g.d <= 0.0:
        return math.copysign(g.p * limit, error)
    v0 = g.p * limit / g.d
    speed = math.sqrt(v0 * v0 + 2.0 * g.braking_deceleration * (abs(error) - limit))
    return math.copysign(g.d * speed, error)


def _clamp_checks(values):
    errors = []
    if values['u_clamp_min'] >= values['u_clamp_max']:
        errors.append(f'output clamp: need u_clamp_min < u_clamp_max, got '
                      f'[{values["u_clamp_min"]}, {values["u_clamp_max"]}] N m')
    return errors


#: Gains as parameters (names = Gains fields); a node declares them under a prefix.
GAINS_SCHEMA = Schema(_gains_params(), [_clamp_checks])


def gains_errors(gains: Gains) -> list:
    """All problems with ``gains`` as 'field: reason' strings (empty when usable)."""
    values = {f.name: getattr(gains, f.name) for f in fields(gains)}
    values = {k: float(v) if isinstance(v, int) and not isinstance(v, bool) else v
              for k, v in values.items()}
    return GAINS_SCHEMA.validate(values)


def gains_with(gains: Gains, changes: dict) -> Gains:
    """Copy of ``gains`` with {field: value} changes (ints become floats); unvalidated."""
    names = {f.name for f in fields(gains)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise KeyError(f'unknown gains {unknown}; expected {sorted(names)}')
    converted = {k: (float(v) if k != 'antiwindup_strategy' and _is_number(v) else v)
                 for k, v in changes.items()}
    return replace(gains, **converted)


class PidTerms(NamedTuple):
    """One sample's introspection, all N m except error [rad]."""

    error: float
    p: float
    i: float
    d: float
    output: float
    feedforward: float
    unsaturated: float


def _clamp(value, low, high):
    return low if value < low else high if value > high else value   # min(max()), faster


class Pid:
    """A discrete PID; call ``update`` once per sample with its dt [s]."""

    def __init__(self, gains: Gains = Gains()):
        gains.validate()
        self._gains = gains
        self.reset()

    @property
    def gains(self) -> Gains:
        return self._gains

    def set_gains(self, gains: Gains) -> None:
        """Swap gains without a bump (raises ValueError on bad gains, keeping the old).

        The integral term is kept, clipped to the new clamp, and dropped when
        the new i is 0 (a PD has no integral term).
        """
        gains.validate()
        self._gains = gains
        self._i_term = 0.0 if gains.i == 0.0 else \
            _clamp(self._i_term, gains.i_clamp_min, gains.i_clamp_max)

    def reset(self, save_i_term: bool = False) -> None:
        """Zero the output and the derivative memory; the integral too unless saved."""
        if not save_i_term:
            self._i_term = 0.0
        self._last_measurement = None
        self._filtered_velocity = 0.0
        self._terms = PidTerms(0.0, 0.0, self._i_term, 0.0, 0.0, 0.0, 0.0)
        self.rejected: Optional[str] = None

    def bumpless_reset(self, output: Optional[float] = None) -> None:
        """Restart the derivative memory and set the integral term so that, with
        the last sample's error, velocity and feed-forward, the output is
        ``output`` [N m] (default: the last output), as far as the integral
        clamp allows. Use it to take over from another controller.
        """
        g, t = self._gains, self._terms
        target = t.output if output is None else float(output)
        self._i_term = 0.0 if g.i == 0.0 else \
            _clamp(target - t.p - t.d - t.feedforward, g.i_clamp_min, g.i_clamp_max)
        self._terms = t._replace(i=self._i_term, output=target,
                                 unsaturated=t.p + self._i_term + t.d + t.feedforward)
        self._last_measurement = None
        self.rejected = None

    @property
    def terms(self) -> PidTerms:
        """The last accepted sample's error and terms (see the module docstring)."""
        return self._terms

    @property
    def output(self) -> float:
        """The last output u [N m]."""
        return self._terms.output

    @property
    def i_term(self) -> float:
        """The integral term the next sample will use, I_k+1 [N m]."""
        return self._i_term

    def update(self, setpoint: float, measurement: float, dt: float,
               setpoint_velocity: float = 0.0,
               measured_velocity: Optional[float] = None,
               feedforward: float = 0.0) -> float:
        """One sample: theta_d, theta [rad], dt [s], theta_dot_d, theta_dot [rad/s] and a
        feed-forward torque tau_ff [N m] -> u [N m].

        ``measured_velocity`` None: differentiate ``measurement`` (filtered).
        On bad input returns the last output unchanged; see ``rejected``.
        """
        reason = _input_problem(setpoint, measurement, dt, setpoint_velocity, measured_velocity,
                                feedforward)
        if reason:
            self.rejected = reason
            return self._terms.output
        self.rejected = None
        g = self._gains

        if measured_velocity is not None:
            velocity = measured_velocity
        elif self._last_measurement is None:
            velocity = 0.0                       # first sample: nothing to difference
        else:
            raw = (measurement - self._last_measurement) / dt
            self._filtered_velocity += dt / (g.derivative_filter_tau + dt) * \
                (raw - self._filtered_velocity)
            velocity = self._filtered_velocity
        self._last_measurement = measurement

        error = setpoint - measurement
        p_term = proportional_term(g, error)
        i_term = self._i_term
        d_term = -g.d * velocity
        ff_term = g.velocity_feedforward * setpoint_velocity + feedforward
        unsaturated = p_term + i_term + d_term + ff_term
        output = _clamp(unsaturated, g.u_clamp_min, g.u_clamp_max)

        step = g.i * error * dt
        if g.antiwindup_strategy == 'back_calculation':
            step += min(dt / g.effective_tracking_time_constant(), 1.0) * (output - unsaturated)
        elif g.antiwindup_strategy == 'conditional_integration':
            if output != unsaturated and error * (unsaturated - output) > 0.0:
                step = 0.0
        self._i_term = 0.0 if g.i == 0.0 else \
            _clamp(i_term + step, g.i_clamp_min, g.i_clamp_max)

        self._terms = PidTerms(error, p_term, i_term, d_term, output, ff_term, unsaturated)
        return output


def _input_problem(setpoint, measurement, dt, setpoint_velocity, measured_velocity,
                   feedforward=0.0):
    """Why a sample cannot be used, or None."""
    # The usual sample, all floats: a sum of floats is finite only if each one is (a
    # sum that overflows falls through to the checks one by one, which accept it).
    if type(setpoint) is type(measurement) is type(dt) is type(setpoint_velocity) \
            is type(feedforward) is float and dt > 0.0 \
            and math.isfinite(setpoint + measurement + dt + setpoint_velocity + feedforward) \
            and (measured_velocity is None or type(measured_velocity) is float
                 and math.isfinite(measured_velocity)):
        return None
    if not _is_number(dt) or dt <= 0.0:
        return f'dt: must be a finite number > 0 s, got {dt!r}'
    for name, value in (('setpoint', setpoint), ('measurement', measurement),
                        ('setpoint_velocity', setpoint_velocity),
                        ('feedforward', feedforward)):
        if not _is_number(value):
            return f'{name}: must be a finite number, got {value!r}'
    if measured_velocity is not None and not _is_number(measured_velocity):
        return f'measured_velocity: must be a finite number or None, got {measured_velocity!r}'
    return None
