"""One motor's controller (pure, no rclpy): the PID and the rules around it.

The motor_pid node feeds it its inputs with their times and publishes what it
returns; all behaviour is here:

* until the first setpoint: zero torque (nothing to hold yet);
* each motor state -> one PID sample, dt from the states' stamps (the
  plant's time, not the delivery's); the command carries the state's stamp
  verbatim, also the zero torque before the first setpoint (the plant accepts
  only answers to its own recent states: vsa_arm_control.authority);
* a repeated stamp (a lockstep plant republishing while stalled) is answered
  with the torque already computed for it, no new PID sample;
* setpoint older than ``setpoint_timeout`` [s]: keep regulating to it with
  theta_dot_d = 0 (the arm holds its pose at its stiffness, never limp);
* state older than ``state_timeout`` [s]: stop commanding (blind: the plant or
  bridge treats a motor whose command goes stale as disabled), and restart
  the derivative and dt memory when states come back; the integral stays;
* a sample the PID refuses (dt <= 0: stamps must increase) keeps the last
  torque.

Each rule that fires reports once through ``problems`` (key, text); the node
logs them, throttled, and counts them on /diagnostics.
"""

from typing import NamedTuple, Optional

from .inputs import MOTOR_ANGLE, MOTOR_RATE, MOTOR_SETPOINT_ANGLE, MOTOR_SETPOINT_RATE, \
    MOTOR_TORQUE
from .pid import Gains, Pid

# The physical range of each field the motor_pid node reads ({topic: {field: Bound}}).
INPUT_RANGES = {
    'motor_setpoint': {'position': MOTOR_SETPOINT_ANGLE, 'velocity': MOTOR_SETPOINT_RATE,
                       'effort': MOTOR_TORQUE},
    'motor_states': {'position': MOTOR_ANGLE, 'velocity': MOTOR_RATE, 'effort': MOTOR_TORQUE},
}


class MotorCommand(NamedTuple):
    stamp_ns: int      # stamp of the motor state it answers [ns]
    torque: float      # N m at the output shaft


class MotorController:
    """PID + freshness rules for one motor; times are integer nanoseconds of one clock."""

    def __init__(self, gains: Gains = Gains(), state_timeout=0.1, setpoint_timeout=1.0,
                 nominal_dt=1e-3):
        self.pid = Pid(gains)
        self.configure(state_timeout, setpoint_timeout, nominal_dt)
        self.setpoint_value = None       # (theta_d [rad], theta_dot_d [rad/s], effort [N m])
        self._setpoint_ns = None
        self._state_ns = None            # receipt time of the last state
        self._last_stamp_ns = None       # stamp of the last PID sample
        self._holding = False
        self.problems = []               # (key, text) since the node last read them

    def configure(self, state_timeout, setpoint_timeout, nominal_dt):
        """Timeouts [s] and the dt [s] of the first sample after a (re)start."""
        self.state_timeout_ns = state_timeout * 1e9
        self.setpoint_timeout_ns = setpoint_timeout * 1e9
        self.nominal_dt = nominal_dt

    def set_setpoint(self, now_ns, position, velocity=0.0, effort=0.0):
        """A new setpoint: theta_d [rad], theta_dot_d [rad/s], feed-forward torque [N m]."""
        self.setpoint_value = (position, velocity, effort)
        self._setpoint_ns = now_ns
        self._holding = False

    def state_fresh(self, now_ns, within_ns=None) -> bool:
        """A state received no longer than ``within_ns`` (default: state_timeout) ago."""
        limit = self.state_timeout_ns if within_ns is None else within_ns
        return self._state_ns is not None and now_ns - self._state_ns <= limit

    def input_ages(self, now_ns):
        """(state age, setpoint age) [s], None for an input never received."""
        def age(t):
            return None if t is None else (now_ns - t) * 1e-9
        return age(self._state_ns), age(self._setpoint_ns)

    def on_state(self, now_ns, stamp_ns, position, velocity=None) -> MotorCommand:
        """A motor state (theta [rad], theta_dot [rad/s] or None) received at now_ns,
        stamped stamp_ns (0 = unstamped: the receipt time is used)."""
        self._state_ns = now_ns
        answered = stamp_ns
        if stamp_ns <= 0:
            stamp_ns = now_ns
        setpoint = self.setpoint_value
        if setpoint is None:
            return MotorCommand(answered, 0.0)
        last_ns = self._last_stamp_ns
        pid = self.pid
        if stamp_ns == last_ns:
            return MotorCommand(answered, pid.output)
        theta_d, velocity_d, effort = setpoint
        if now_ns - self._setpoint_ns > self.setpoint_timeout_ns:
            if not self._holding:
                self._holding = True
                self.problems.append(('stale_setpoint', 'motor_setpoint older than '
                                      f'setpoint_timeout: holding {theta_d:.4f} rad'))
            velocity_d = 0.0
        dt = self.nominal_dt if last_ns is None else (stamp_ns - last_ns) * 1e-9
        torque = pid.update(theta_d, position, dt, velocity_d, velocity, effort)
        if pid.rejected:
            self.problems.append(('sample', f'sample skipped, last torque kept: '
                                  f'{pid.rejected} (motor_states stamps must increase)'))
        else:
            self._last_stamp_ns = stamp_ns
        return MotorCommand(answered, torque)

    def on_watchdog(self, now_ns) -> Optional[str]:
        """Periodic check; returns a problem text when the state just went stale."""
        if self._state_ns is None or self.state_fresh(now_ns) or self._last_stamp_ns is None:
            return None
        self._last_stamp_ns = None                # restart dt and the derivative
        self.pid.reset(save_i_term=True)
        text = 'motor_states older than state_timeout: not commanding until states return'
        self.problems.append(('stale_state', text))
        return text
