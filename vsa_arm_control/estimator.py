"""The estimator's behaviour (pure, no rclpy): stiffness, spring and external torque from
measurements.

From what the rig measures (vsa_arm_control.estimation):

* stiffness per joint from the spring tensions (eq. 1 inverted on the taut
  branch, K = RJ^2 (F1' + F2')) and from the motor angles (eq. 12, which
  assumes both tendons taut);
* the spring torque per joint from the tensions (eq. 8);
* the external torque per joint: a momentum observer on the 2-link model
  (q, q' and tau_E, from the tensions or from joint_states.effort), time
  constant 1/``external_torque.gain``.

``ESTIMATOR_SCHEMA`` is the node's parameter table, ``INPUT_RANGES`` the
physical range of each field it reads (vsa_arm_control.inputs). ``Estimator``
keeps the latest tensions and motor angles; ``update(t, q, dq, tau_e)`` on
each new joint sample returns the estimates. A sample whose time does not
increase is not a new one (nothing changes); a gap longer than
MAX_SAMPLE_GAP_S restarts the observer (its estimate starts again at 0).
"""

from typing import NamedTuple

from .collision import MAX_SAMPLE_GAP_S
from .estimation import MomentumObserver, spring_torques, stiffness_from_motor_angles, \
    stiffness_from_tensions
from .inputs import JOINT_ANGLE, JOINT_RATE, JOINT_TORQUE, MOTOR_ANGLE, TENSION
from .model import MODEL_SCHEMA
from .parameters import Param, Schema

SOURCES = ('tensions', 'joint_states')

ESTIMATOR_SCHEMA = Schema([
    Param('update_rate', 250.0, 'estimates per second (each takes the newest joint_states, '
          'motor_states and spring_tension)', 'Hz', low=1.0, high=2000.0, read_only=True),
    Param('time_source', 'node_clock', 'when it updates: node_clock (a timer at update_rate) '
          'or joint_states (the plant\'s: on each joint_states a period newer than the '
          'last update; for a lockstep plant, with no /clock taken per step)', read_only=True,
          choices=('node_clock', 'joint_states')),
    Param('external_torque.source', 'tensions', 'the spring torque tau_E the observer uses: '
          'from the measured tensions (eq. 8) or joint_states.effort', choices=SOURCES),
    Param('external_torque.gain', 50.0, 'momentum observer gain K_O: the estimate follows the '
          'external torque with time constant 1/K_O (stable for K_O / update_rate < 2)',
          '1/s', low=0.0, low_open=True, high=1000.0),
]) + MODEL_SCHEMA.prefixed('model.')

INPUT_RANGES = {
    'joint_states': {'position': JOINT_ANGLE, 'velocity': JOINT_RATE, 'effort': JOINT_TORQUE},
    'motor_states': {'position': MOTOR_ANGLE},
    'spring_tension': {'data': TENSION},
}


class Estimates(NamedTuple):
    """One update's estimates, joints order, SI."""

    stiffness_tensions: tuple     # N m/rad, from the tensions (None without them)
    stiffness_motor_angles: tuple  # N m/rad, eq. 12 (None without motor angles)
    spring_torque: tuple          # N m, eq. 8 from the tensions (None without them)
    external_torque: tuple        # N m, the momentum observer (None without its tau_E)


class Estimator:
    """Latest tensions and motor angles + the momentum observer (see the module doc)."""

    def __init__(self, params, source='tensions', gain=50.0):
        if source not in SOURCES:
            raise ValueError(f'source: must be one of {", ".join(SOURCES)}, got {source!r}')
        self.params = params
        self.source = source
        self.observer = MomentumObserver(params, gain)
        self.tensions = None          # N, motors order
        self.motor_angles = None      # rad, motors order
        self._t = None

    def configure(self, source, gain):
        """Another tau_E source or gain: the observer restarts."""
        self.__init__(self.params, source, gain)

    def update(self, t, q, dq, tau_e=None) -> Estimates:
        """A joint sample at t [s]: q [rad], q' [rad/s], joint_states.effort tau_E [N m] or None.

        Returns None when t is not later than the last sample's.
        """
        if self._t is not None and t <= self._t:
            return None
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        p, f = self.params, self.tensions
        spring = spring_torques(p, f) if f is not None else None
        observed = spring if self.source == 'tensions' else tau_e
        external = None
        if observed is None:
            self.observer.reset()
        else:
            if dt > MAX_SAMPLE_GAP_S:
                self.observer.reset()
            external = self.observer.update(q, dq, observed, dt)
        return Estimates(stiffness_from_tensions(p, f) if f is not None else None,
                         stiffness_from_motor_angles(p, self.motor_angles)
                         if self.motor_angles is not None else None,
                         spring, external)
