"""Antagonistic VSA joint model and planar 2-link gravity (pure, no rclpy).

Implements paper section II as corrected in docs/design.md (the physics), in SI units:

* spring force, eq. 1, with a slack extension below the fit region;
* tendon stretch, eqs. 3-4; joint torque, eq. 8; motor load torques, eqs. 9-10;
* joint stiffness, eq. 12, and equilibrium, eqs. 13-14;
* the planar 2-link arm's gravity, inertia and inverse dynamics (eq. 11) are
  in vsa_arm_control.arm_dynamics, re-exported here (q = 0 hangs straight
  down, positive q raises the link).

Slack extension (the paper's fit holds only for stretch >= 0): below zero the
force continues with the fit's slope at zero, b, from (0, c) down to 0 at
stretch -c/b, and is 0 beyond. It is continuous, C1 at 0, monotone and never
negative: a tendon can pull, never push.
"""

from dataclasses import dataclass, field, fields, replace
import functools
import math

import numpy as np

from .arm_dynamics import gravity_torques, inverse_dynamics, mass_matrix  # noqa: F401
from .parameters import Param, Schema, strip_prefix

GRAVITY = 9.81  # m/s^2

JOINTS = ('shoulder', 'elbow')
MOTORS = ('shoulder_m1', 'shoulder_m2', 'elbow_m1', 'elbow_m2')


@dataclass(frozen=True)
class SpringParams:
    """Eq. 1 fit F = a dl^2 + b dl + c (dl >= 0) and the tendon tension limit."""

    a: float = 4.804e4          # N/m^2  (paper: 4.804 N/cm^2)
    b: float = 157.4            # N/m    (paper: 1.574 N/cm)
    c: float = 2.571            # N      (preload at dl = 0)
    max_tension: float = 2500.0  # N, actuator limit (paper section II.A)


@dataclass(frozen=True)
class ActuatorParams:
    """One antagonistic joint actuator: pulleys, motors, stiffness range."""

    motor_pulley_radius: float = 0.020   # m, Rs (Table I)
    joint_pulley_radius: float = 0.040   # m, RJ (Table I prints it as "R_s")
    rotor_inertia: float = 67.9e-7       # kg m^2, J_m (67.9 g cm^2, Table I)
    gear_ratio: float = 96.0             # output/rotor (Table I)
    motor_damping: float = 0.02          # N m s/rad at the output shaft (ASSUMPTION)
    motor_torque_limit: float = 6.0      # N m at the output shaft (ASSUMPTION)
    theta_sum_max: float = 3.1           # rad, max theta1 + theta2 (DESIGN: ~3.1)

    @functools.cached_property
    def motor_inertia(self) -> float:
        """Rotor inertia reflected to the output shaft, J = n^2 J_m [kg m^2]."""
        return self.gear_ratio ** 2 * self.rotor_inertia


@dataclass(frozen=True)
class LinkParams:
    """A rigid link: mass, length (joint to next joint), centre of mass, inertia."""

    mass: float                 # kg
    length: float               # m, joint axis to the next joint / tip
    com: float                  # m, joint axis to the centre of mass
    inertia: float              # kg m^2, about the centre of mass
    damping: float = 0.04       # N m s/rad, joint viscous damping D


@dataclass(frozen=True)
class JointLimits:
    """Software position limits per joint, JOINTS order [rad] (ASSUMPTION for the rig).

    Setpoints outside them are refused; the simulator puts its mechanical end
    stops a little beyond them.
    """

    lower: tuple = (-2.0, -2.0)   # rad, (shoulder, elbow)
    upper: tuple = (2.0, 2.0)     # rad


@dataclass(frozen=True)
class ArmParams:
    """The whole 2-DOF arm: one spring law, one actuator design, two links."""

    spring: SpringParams = field(default_factory=SpringParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    # Shoulder link, Table I: the paper's M = I + m L^2 and G = m g L sin q put
    # the mass at L = 0.30 m (Table I prints "0.3 mm").
    upper_arm: LinkParams = field(default_factory=lambda: LinkParams(
        mass=0.303, length=0.30, com=0.30, inertia=0.005, damping=0.04))
    # Forearm: not in the paper (ASSUMPTION): 0.25 m, 0.2 kg uniform rod.
    forearm: LinkParams = field(default_factory=lambda: LinkParams(
        mass=0.2, length=0.25, com=0.125, inertia=0.2 * 0.25 ** 2 / 12.0, damping=0.04))
    gravity: float = GRAVITY    # m/s^2 (set 0 for a horizontal arm)
    limits: JointLimits = field(default_factory=JointLimits)

    def validate(self) -> None:
        """Raise ValueError naming the first field that is not physical."""
        problems = validation_errors(self)
        if problems:
            raise ValueError('; '.join(problems))

    # Cached (the fields are frozen): the control loop reads them many times per update.
    @functools.cached_property
    def stiffness_min(self) -> float:
        """Stiffness with theta1 + theta2 = 0, eq. 12: 2 b RJ^2 [N m/rad]."""
        return stiffness_from_sum(self, 0.0)

    @functools.cached_property
    def stiffness_max(self) -> float:
        """Stiffness at the motor-angle-sum limit, eq. 12 [N m/rad]."""
        return stiffness_from_sum(self, self.actuator.theta_sum_max)


def _model_params():
    d = ArmParams()
    s, act, up, fo = d.spring, d.actuator, d.upper_arm, d.forearm
    pos = dict(low=0.0, low_open=True)
    nonneg = dict(low=0.0)
    rows = [
        ('spring.a', s.a, 'spring fit F = a dl^2 + b dl + c: a (eq. 1)', 'N/m^2', pos),
        ('spring.b', s.b, 'spring fit: b (eq. 1)', 'N/m', pos),
        ('spring.c', s.c, 'spring fit: c, the preload at dl = 0 (eq. 1)', 'N', pos),
        ('spring.max_tension', s.max_tension, 'tendon tension limit', 'N', pos),
        ('actuator.motor_pulley_radius', act.motor_pulley_radius, 'motor pulley radius Rs',
         'm', pos),
        ('actuator.joint_pulley_radius', act.joint_pulley_radius, 'joint pulley radius RJ',
         'm', pos),
        ('actuator.rotor_inertia', act.rotor_inertia, 'motor rotor inertia J_m', 'kg m^2', pos),
        ('actuator.gear_ratio', act.gear_ratio, 'gearbox ratio n (motor turns per output turn)',
         '', pos),
        ('actuator.motor_damping', act.motor_damping,
         'motor viscous damping at the output shaft', 'N m s/rad', nonneg),
        ('actuator.motor_torque_limit', act.motor_torque_limit,
         'motor torque limit at the output shaft', 'N m', pos),
        ('actuator.theta_sum_max', act.theta_sum_max,
         'upper limit of theta1 + theta2 (sets K max, eq. 12)', 'rad', pos),
        ('upper_arm.mass', up.mass, 'upper arm mass', 'kg', pos),
        ('upper_arm.length', up.length, 'upper arm length, shoulder to elbow', 'm', pos),
        ('upper_arm.com', up.com, 'upper arm centre of mass from the shoulder', 'm', nonneg),
        ('upper_arm.inertia', up.inertia, 'upper arm inertia about its centre of mass',
         'kg m^2', nonneg),
        ('upper_arm.damping', up.damping, 'shoulder joint viscous damping D', 'N m s/rad',
         nonneg),
        ('forearm.mass', fo.mass, 'forearm mass', 'kg', nonneg),
        ('forearm.length', fo.length, 'forearm length, elbow to tip', 'm', pos),
        ('forearm.com', fo.com, 'forearm centre of mass from the elbow', 'm', nonneg),
        ('forearm.inertia', fo.inertia, 'forearm inertia about its centre of mass', 'kg m^2',
         nonneg),
        ('forearm.damping', fo.damping, 'elbow joint viscous damping', 'N m s/rad', nonneg),
        ('gravity', d.gravity, 'gravitational acceleration (0 for a horizontal arm)', 'm/s^2',
         nonneg),
        ('limits.lower', list(d.limits.lower), 'lower joint position limits (shoulder, elbow)',
         'rad', dict(length=2, low=-math.pi, high=math.pi)),
        ('limits.upper', list(d.limits.upper), 'upper joint position limits (shoulder, elbow)',
         'rad', dict(length=2, low=-math.pi, high=math.pi)),
    ]
    return [Param(name, value if isinstance(value, list) else float(value), text, unit,
                  read_only=True, **bounds)
            for name, value, text, unit, bounds in rows]


def _model_checks(values):
    errors = []
    if values['spring.max_tension'] <= values['spring.c']:
        errors.append(f'spring.max_tension: must exceed the preload c = {values["spring.c"]} N')
    for link in ('upper_arm', 'forearm'):
        com, length = values[f'{link}.com'], values[f'{link}.length']
        if com > length:
            errors.append(f'{link}.com: must be <= {link}.length ({length} m), got {com}')
    lower, upper = values['limits.lower'], values['limits.upper']
    if not all(lo < hi for lo, hi in zip(lower, upper)):
        errors.append(f'limits: need lower < upper per joint, got {list(lower)} / {list(upper)}')
    return errors


#: The arm model as parameters (names as in ``flatten``); nodes declare it under ``model.``.
MODEL_SCHEMA = Schema(_model_params(), [_model_checks])


def validation_errors(params: ArmParams) -> list:
    """All problems with the model parameters, as 'field: reason' strings."""
    flat = {}
    for f in fields(params):
        value = getattr(params, f.name)
        if hasattr(value, '__dataclass_fields__'):
            flat.update({f'{f.name}.{g.name}': getattr(value, g.name) for g in fields(value)})
        else:
            flat[f.name] = value
    return MODEL_SCHEMA.validate(_as_floats(flat))


def _as_floats(flat):
    """Numbers of any real type are fine in code; the schema's float strictness is for ROS."""
    def conv(v):
        if isinstance(v, (list, tuple)):
            return [conv(e) for e in v]
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v
    return {k: conv(v) for k, v in flat.items()}


def arm_params_from(values: dict, prefix: str = '') -> ArmParams:
    """ArmParams from {prefix + dotted name: value} (e.g. a node's ``model.*`` parameters)."""
    params = with_overrides(ArmParams(), strip_prefix(values, prefix) if prefix else values)
    params.validate()
    return params


def with_overrides(params: ArmParams, flat: dict) -> ArmParams:
    """Copy of params with dotted-name overrides, e.g. {'spring.a': 4.8e4}."""
    groups = {}
    top = {}
    for name, value in flat.items():
        group, _, key = name.partition('.')
        if key:
            groups.setdefault(group, {})[key] = value
        else:
            top[group] = value
    for group, values in groups.items():
        if not hasattr(params, group):
            raise KeyError(f'unknown model parameter group {group!r}')
        sub = getattr(params, group)
        unknown = set(values) - {f.name for f in fields(sub)}
        if unknown:
            raise KeyError(f'unknown model parameters {sorted(group + "." + u for u in unknown)}')
        top[group] = replace(sub, **{k: tuple(float(e) for e in v) if isinstance(v, (list, tuple))
                                     or hasattr(v, 'tolist') else float(v)
                                     for k, v in values.items()})
    return replace(params, **top)


def flatten(params: ArmParams) -> dict:
    """Dotted-name view of the parameters, the inverse of with_overrides."""
    flat = {}
    for f in fields(params):
        value = getattr(params, f.name)
        if hasattr(value, '__dataclass_fields__'):
            for g in fields(value):
                v = getattr(value, g.name)
                flat[f'{f.name}.{g.name}'] = [float(e) for e in v] if isinstance(v, tuple) \
                    else float(v)
        else:
            flat[f.name] = float(value)
    return flat


# --- spring (eq. 1 with slack extension) -----------------------------------

def spring_force(spring: SpringParams, stretch):
    """Tendon tension F(dl) [N] for stretch dl [m]; eq. 1 for dl >= 0, slack below."""
    if isinstance(stretch, (float, int)):  # scalar fast path (the control loop's case)
        if stretch >= 0.0:
            return (spring.a * stretch + spring.b) * stretch + spring.c
        return max(spring.c + spring.b * stretch, 0.0)
    dl = np.asarray(stretch, dtype=float)
    taut = spring.a * dl * dl + spring.b * dl + spring.c
    slack = np.maximum(spring.c + spring.b * dl, 0.0)
    out = np.where(dl >= 0.0, taut, slack)
    return out if out.ndim else float(out)


def spring_slope(spring: SpringParams, stretch):
    """dF/d(dl) [N/m]: 2 a dl + b taut, b in the slack ramp, 0 fully slack."""
    if isinstance(stretch, (float, int)):
        if stretch >= 0.0:
            return 2.0 * spring.a * stretch + spring.b
        return spring.b if stretch > -spring.c / spring.b else 0.0
    dl = np.asarray(stretch, dtype=float)
    out = np.where(dl >= 0.0, 2.0 * spring.a * dl + spring.b,
                   np.where(dl > -spring.c / spring.b, spring.b, 0.0))
    return out if out.ndim else float(out)


def spring_stretch(spring: SpringParams, tension):
    """Inverse of spring_force: stretch dl [m] giving tension F [N] (F >= 0).

    F = 0 maps to -c/b, the start of the slack region (any shorter stretch also
    gives 0).
    """
    if isinstance(tension, (float, int)) and tension >= 0.0:
        if tension >= spring.c:
            disc = spring.b ** 2 - 4.0 * spring.a * (spring.c - tension)
            return (-spring.b + math.sqrt(disc)) / (2.0 * spring.a)
        return (tension - spring.c) / spring.b
    f = np.asarray(tension, dtype=float)
    if np.any(f < 0.0):
        raise ValueError('tension must be >= 0 (a tendon cannot push)')
    disc = spring.b ** 2 - 4.0 * spring.a * (spring.c - np.maximum(f, spring.c))
    taut = (-spring.b + np.sqrt(disc)) / (2.0 * spring.a)
    out = np.where(f >= spring.c, taut, (f - spring.c) / spring.b)
    return out if out.ndim else float(out)


@functools.lru_cache(maxsize=16)
def max_stretch(spring: SpringParams) -> float:
    """Stretch at the tension limit [m]."""
    return spring_stretch(spring, spring.max_tension)


# --- one antagonistic joint (eqs. 3-14) ------------------------------------

def tendon_stretch(actuator: ActuatorParams, q, theta1, theta2):
    """Eqs. 3-4: (dl1, dl2) [m]; dl1 = Rs th1 - RJ q, dl2 = Rs th2 + RJ q."""
    rs, rj = actuator.motor_pulley_radius, actuator.joint_pulley_radius
    return rs * theta1 - rj * q, rs * theta2 + rj * q


def tendon_tensions(params: ArmParams, q, theta1, theta2):
    """(F1, F2) [N] at joint angle q and motor angles theta1, theta2 (eqs. 5-6)."""
    dl1, dl2 = tendon_stretch(params.actuator, q, theta1, theta2)
    return spring_force(params.spring, dl1), spring_force(params.spring, dl2)


def joint_torque(params: ArmParams, q, theta1, theta2):
    """Eq. 8: spring torque on the joint, tau_E = RJ (F1 - F2) [N m]."""
    f1, f2 = tendon_tensions(params, q, theta1, theta2)
    return params.actuator.joint_pulley_radius * (f1 - f2)


def motor_load_torques(params: ArmParams, q, theta1, theta2):
    """Eqs. 9-10: torque each spring puts on its motor shaft, Rs F_i [N m]."""
    f1, f2 = tendon_tensions(params, q, theta1, theta2)
    rs = params.actuator.motor_pulley_radius
    return rs * f1, rs * f2


def joint_stiffness(params: ArmParams, q, theta1, theta2):
    """Exact local stiffness K = -d tau_E/dq = RJ^2 (F1' + F2') [N m/rad].

    Equals eq. 12 wherever both tendons are taut; smaller where one is slack.
    """
    dl1, dl2 = tendon_stretch(params.actuator, q, theta1, theta2)
    rj = params.actuator.joint_pulley_radius
    return rj ** 2 * (spring_slope(params.spring, dl1) + spring_slope(params.spring, dl2))


def stiffness_from_sum(params: ArmParams, theta_sum):
    """Eq. 12: K = 2 a Rs RJ^2 (th1 + th2) + 2 b RJ^2 [N m/rad] (both taut)."""
    s, act = params.spring, params.actuator
    rj2 = act.joint_pulley_radius ** 2
    return 2.0 * s.a * act.motor_pulley_radius * rj2 * theta_sum + 2.0 * s.b * rj2


def sum_from_stiffness(params: ArmParams, stiffness):
    """Inverse of eq. 12: th1 + th2 = (K - 2 b RJ^2) / (2 a Rs RJ^2) [rad]."""
    s, act = params.spring, params.actuator
    rj2 = act.joint_pulley_radius ** 2
    return (stiffness - 2.0 * s.b * rj2) / (2.0 * s.a * act.motor_pulley_radius * rj2)


def equilibrium_offset(params: ArmParams, theta1, theta2):
    """Eq. 13: unloaded equilibrium q0 = Rs (th1 - th2) / (2 RJ) [rad]."""
    act = params.actuator
    return act.motor_pulley_radius * (theta1 - theta2) / (2.0 * act.joint_pulley_radius)


def equilibrium(params: ArmParams, theta1: float, theta2: float, load_torque: float = 0.0):
    """Joint angle q [rad] where tau_E(q) = load_torque, for fixed motor angles.

    Eq. 14 (q0 - T/K) when both tendons are taut there; otherwise the exact
    root of the monotone spring torque. Raises ValueError when the springs
    cannot supply the load at all.
    """
    q0 = equilibrium_offset(params, theta1, theta2)
    k = stiffness_from_sum(params, theta1 + theta2)
    q = q0 - load_torque / k
    dl1, dl2 = tendon_stretch(params.actuator, q, theta1, theta2)
    if dl1 >= 0.0 and dl2 >= 0.0:
        return q

    def residual(qq):
        return joint_torque(params, qq, theta1, theta2) - load_torque

    from scipy.optimize import brentq   # here, not at import: no node calls this (0.3 s)

    # tau_E is non-increasing in q and saturates once a tendon is fully slack;
    # bracket the root by widening around q0.
    lo, hi = q0 - 1.0, q0 + 1.0
    for _ in range(60):
        if residual(lo) >= 0.0 >= residual(hi):
            break
        lo, hi = lo - (hi - lo), hi + (hi - lo)
    else:
        raise ValueError(f'the springs cannot supply a load of {load_torque} N m')
    return brentq(residual, lo, hi, xtol=1e-14, rtol=1e-14)
