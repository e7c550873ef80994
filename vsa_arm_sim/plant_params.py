"""Parameters of the simulated arm beyond the model: contact, end stops, payload (pure).

``lumped_constants`` folds the model and a payload into the scalars the
plant's equations and the fused RK4 kernel use (vsa_arm_sim.plant,
vsa_arm_sim.integrator).
"""

from dataclasses import dataclass
import math

from vsa_arm_control.model import ArmParams

NO_PAYLOAD = (0.0, 0.0)


def _finite_errors(prefix, values, positive):
    errors = []
    for name, value in values:
        if not isinstance(value, (int, float)) or isinstance(value, bool) \
                or not math.isfinite(value):
            errors.append(f'{prefix}.{name}: must be a finite number, got {value!r}')
        elif positive is True and value <= 0.0:
            errors.append(f'{prefix}.{name}: must be > 0, got {value}')
        elif positive is False and value < 0.0:
            errors.append(f'{prefix}.{name}: must be >= 0, got {value}')
    return errors


@dataclass(frozen=True)
class ContactParams:
    """A stiff frictionless floor under the tip (the paper's collision experiment)."""

    enabled: bool = False
    height: float = -0.5        # m, surface height y, shoulder axis at 0, up positive
    stiffness: float = 1.0e4    # N/m, normal spring k
    damping: float = 1.0e4      # N s/m^2, Hunt-Crossley c: damper force c d d'
                                #   (restitution ~0.67 at 0.5 m/s)

    def validation_errors(self) -> list:
        """Problems as 'contact.field: reason' strings (empty when fine)."""
        return (_finite_errors('contact', [('height', self.height)], None)
                + _finite_errors('contact', [('stiffness', self.stiffness)], True)
                + _finite_errors('contact', [('damping', self.damping)], False))


@dataclass(frozen=True)
class EndStopParams:
    """Mechanical end stops ``margin`` beyond the software limits (model.limits).

    Per joint (shoulder, elbow): stop torque max(0, p (k + c p')) for a
    penetration p [rad] past the stop. The defaults are chosen for RK4 at
    dt = 1 ms (substeps 1):

    * k: the stop's frequency sqrt(k / M_min) stays near 1 / (2 dt), with
      M_min the smallest effective inertia of the joint with the other one
      free (0.037 kg m^2 at the shoulder, 0.0022 at the elbow; a payload only
      adds inertia): omega dt = 0.52 and 0.67 (``stop_frequency_steps``), far
      from RK4's limit of 2.8, and an impact spans 5-6 steps; joint_sim
      refuses stops with omega h > 1 for its RK4 step h;
    * c = 0.06 k: a 30 rad/s runaway of the unloaded arm ends 2.3 degrees
      past the stop and rebounds at about 0.4 of its speed; impacts up to
      150 rad/s match a 0.1 ms reference run, while c = 0.08 k breaks down
      there (the damper's rate c p / M outgrows 1 / dt);
    * static compliance: 50 N m (the external-torque input limit) pushes the
      elbow 0.05 rad into its stop, the shoulder 0.005 rad.
    """

    enabled: bool = True
    margin: float = 0.1                  # rad beyond model.limits.lower / upper
    stiffness: tuple = (1.0e4, 1.0e3)    # N m/rad, k per joint
    damping: tuple = (6.0e2, 6.0e1)      # N m s/rad^2, Hunt-Crossley c per joint

    def validation_errors(self) -> list:
        """Problems as 'end_stops.field: reason' strings (empty when fine)."""
        errors = _finite_errors('end_stops', [('margin', self.margin)], False)
        for name, positive in (('stiffness', True), ('damping', False)):
            values = getattr(self, name)
            if not isinstance(values, (tuple, list)) or len(values) != 2:
                errors.append(f'end_stops.{name}: must be 2 numbers (shoulder, elbow), '
                              f'got {values!r}')
            else:
                errors += _finite_errors('end_stops', [(f'{name}[{j}]', v)
                                                       for j, v in enumerate(values)], positive)
        return errors

    def positions(self, params: ArmParams) -> tuple:
        """(lower_1, upper_1, lower_2, upper_2) stop angles [rad]; +-inf when disabled."""
        if not self.enabled:
            return (-math.inf, math.inf, -math.inf, math.inf)
        lo, hi, m = params.limits.lower, params.limits.upper, self.margin
        return (lo[0] - m, hi[0] + m, lo[1] - m, hi[1] + m)


def payload_tuple(payload) -> tuple:
    """(mass at the upper-arm tip, mass at the forearm tip) [kg] as floats, checked >= 0."""
    masses = tuple(float(m) for m in payload)
    if len(masses) != 2 or not all(math.isfinite(m) and m >= 0.0 for m in masses):
        raise ValueError(f'payload: must be 2 finite masses >= 0 kg (upper-arm tip, '
                         f'forearm tip), got {list(payload)!r}')
    return masses


def lumped_constants(params: ArmParams, payload=NO_PAYLOAD) -> dict:
    """The scalars the equations use: spring fit, radii, lumped M(q) and G(q) terms.

    ``payload`` (m_e, m_t) [kg]: point masses at the elbow (l1 from the
    shoulder) and at the forearm tip (l2 from the elbow).
    """
    s, act, up, fo = params.spring, params.actuator, params.upper_arm, params.forearm
    m_e, m_t = payload
    l1, l2 = up.length, fo.length
    return dict(
        a=s.a, b=s.b, c=s.c, rs=act.motor_pulley_radius, rj=act.joint_pulley_radius,
        # M(q) = [[alpha + 2 beta cos q2, delta + beta cos q2], [., delta]]
        alpha=up.inertia + up.mass * up.com ** 2 + fo.inertia + fo.mass * (
            l1 ** 2 + fo.com ** 2) + m_e * l1 ** 2 + m_t * (l1 ** 2 + l2 ** 2),
        beta=fo.mass * l1 * fo.com + m_t * l1 * l2,
        delta=fo.inertia + fo.mass * fo.com ** 2 + m_t * l2 ** 2,
        # G1 = g1 sin q1 + g2 sin(q1 + q2), G2 = g2 sin(q1 + q2)
        g1=params.gravity * (up.mass * up.com + (fo.mass + m_e + m_t) * l1),
        g2=params.gravity * (fo.mass * fo.com + m_t * l2),
        l1=l1, l2=l2, d1=up.damping, d2=fo.damping,
        jm=act.motor_inertia, dm=act.motor_damping)


def stop_frequency_steps(params: ArmParams, stiffness, h: float) -> tuple:
    """omega h per joint: each end stop's highest frequency times the RK4 step h [s].

    omega = sqrt(k / M_min), M_min the smallest effective inertia of the joint
    with the other joint free (over all elbow angles, no payload: a payload
    only adds inertia). Classical RK4 is stable for omega h < 2.8 and
    accurate through an impact for omega h < ~1.
    """
    k = lumped_constants(params)
    alpha, beta, delta = k['alpha'], k['beta'], k['delta']
    # det M(q2) = alpha delta - delta^2 - beta^2 cos^2 q2
    m_shoulder = alpha - delta - beta * beta / delta
    m_elbow = min((alpha * delta - delta * delta - (beta * c) ** 2) / (alpha + 2.0 * beta * c)
                  for c in (i / 100.0 - 1.0 for i in range(201)))
    return (math.sqrt(stiffness[0] / m_shoulder) * h, math.sqrt(stiffness[1] / m_elbow) * h)
