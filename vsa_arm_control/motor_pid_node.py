"""motor_pid: one motor's position PID (thin rclpy shell around vsa_arm_control.pid).

Run one per motor, e.g. as ``/vsa_arm/shoulder_m1_pid``:

    motor_pid --ros-args -r __ns:=/vsa_arm -r __node:=shoulder_m1_pid -p motor:=shoulder_m1

Topics (relative to the namespace; the two inputs subscribe best effort, so
they match reliable and best-effort publishers):
  sub  motor_setpoint  sensor_msgs/JointState  name = motors, position theta_d [rad],
                                               velocity theta_dot_d [rad/s] (optional);
                                               polled: the latest is taken when a
                                               motor state arrives (or the watchdog runs)
  sub  motor_states    sensor_msgs/JointState  position theta [rad], velocity [rad/s]
                                               (optional: else filtered difference)
  pub  motor_command   sensor_msgs/JointState  name [motor], effort [tau_M, N m];
                                               header.stamp = stamp of the motor
                                               state it answers (now for the safe output)
  pub  ~/pid_state     std_msgs/Float64MultiArray  PID_STATE_FIELDS, one sample
                                               (published only while subscribed)

Trigger: the PID runs on each new motor state (``trigger: motor_state``, the
default), not on a timer. The house rule is "callbacks store, a timer works",
except where latency decides; a PID closing a 1 kHz loop is that case.
Measured round trip motor_states -> motor_command (probe publishing 1 kHz
stamped states, node in its own process on the SingleThreadedExecutor,
2-core machine shared with other test runs; ``python tools/tune_pid.py
latency``, 5 s per design):

    design              median   p90    p99   [ms]   states answered
    on each state        0.52    0.97   1.68          95 %  (load 2.3)
    timer at 1 kHz       0.92    1.94   4.91          85 %
    on each state        0.70    1.20   4.06          98 %  (load 4.0)
    timer at 1 kHz       1.58    3.81   6.59          69 %

The timer adds up to one period of waiting and aliases against the sim's
own 1 kHz clock: some ticks reuse a state, others skip one (the unanswered
states), and it fell to ~840 Hz under load. On each state, dt is the
difference of the motor_states stamps, so the PID integrates in the plant's
time even when delivery jitters; the subscription keeps depth 1 so a late
node answers the newest state, not a backlog. A watchdog timer (every
state_timeout / 4, at most 50 ms) covers the case of no state at all. ``trigger: timer``
remains for state sources without usable stamps.

Safe behaviour (DESIGN.md sec. 5):
  * until the first setpoint: zero torque;
  * motor state older than ``state_timeout``: zero torque, integrator reset,
    throttled warning (a blind loop must not keep pushing);
  * setpoint older than ``setpoint_timeout``: keep regulating to the last
    setpoint with theta_dot_d = 0, throttled warning: the arm holds its pose
    at its stiffness (never falls limp); the torque is fresh, from fresh state;
  * bad input (non-finite, wrong lengths, own motor missing): rejected with a
    throttled warning naming the field; the last good input stays.
"""

from dataclasses import fields
import math
import time

from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .pid import ANTIWINDUP_STRATEGIES, Gains, Pid, gains_errors, gains_with
from .ros_common import PolledInputs, clock_ns, descriptor, float_array, latest_value_qos, \
    on_demand_publisher, on_own_parameters, read_joint_state, spin_nodes, stamp_parts
from .wire import JointStateEncoder

PID_STATE_FIELDS = ('error', 'p', 'i', 'd', 'output', 'feedforward', 'unsaturated')
TRIGGERS = ('motor_state', 'timer')
WARN_PERIOD_S = 2.0
WATCHDOG_MAX_PERIOD_S = 0.05

GAIN_DOCS = {
    'p': ('proportional gain [N m/rad]', 0.0, 1.0e4),
    'i': ('integral gain [N m/(rad s)]; 0 = no integral term', 0.0, 1.0e5),
    'd': ('derivative gain on the measured velocity [N m s/rad]', 0.0, 1.0e3),
    'i_clamp_max': ('upper bound of the integral term [N m], >= 0', 0.0, 1.0e3),
    'i_clamp_min': ('lower bound of the integral term [N m], <= 0', -1.0e3, 0.0),
    'u_clamp_max': ('output (motor torque) upper limit [N m], >= 0', 0.0, 1.0e3),
    'u_clamp_min': ('output (motor torque) lower limit [N m], <= 0', -1.0e3, 0.0),
    'antiwindup_strategy': ('anti-windup: ' + ' | '.join(ANTIWINDUP_STRATEGIES), None, None),
    'tracking_time_constant': ('back_calculation tracking time constant [s]; '
                               '0 = sqrt(d/i), or p/i without d', 0.0, 1.0e3),
    'derivative_filter_tau': ('first-order filter on the differenced position [s], '
                              'used when motor_states has no velocity; 0 = none', 0.0, 10.0),
    'velocity_feedforward': ('torque per setpoint velocity [N m s/rad]; = d makes the D '
                             'term act on the velocity error', 0.0, 1.0e3),
}


class MotorPidNode(PolledInputs, Node):
    """PID from (motor_setpoint, motor_states) to motor_command for one motor."""

    def __init__(self, context=None, **kwargs):
        kwargs.setdefault('node_name', 'motor_pid')
        super().__init__(context=context, **kwargs)
        self.motor = self.declare_parameter(
            'motor', 'shoulder_m1',
            descriptor('the motor this PID drives (a name in motor_setpoint/motor_states)',
                       read_only=True)).value
        if not self.motor:
            raise ValueError(f'{self.get_name()}: parameter motor must not be empty')
        self.trigger = self.declare_parameter(
            'trigger', 'motor_state',
            descriptor('when the PID runs: motor_state (on each new state, default) | '
                       'timer (at rate)', read_only=True,
                       additional='one of: ' + ', '.join(TRIGGERS))).value
        if self.trigger not in TRIGGERS:
            raise ValueError(f'{self.get_name()}: trigger must be one of {TRIGGERS}, '
                             f'got {self.trigger!r}')
        self.declare_parameter('rate', 1000.0, descriptor(
            'PID rate with trigger=timer [Hz]; also the nominal 1/dt of the first '
            'sample after a (re)start', low=1.0, high=10000.0))
        self.declare_parameter('state_timeout', 0.1, descriptor(
            'motor_states older than this -> zero torque, integrator reset [s]',
            low=0.001, high=60.0))
        self.declare_parameter('setpoint_timeout', 1.0, descriptor(
            'motor_setpoint older than this -> hold the last setpoint, '
            'theta_dot_d = 0 [s]', low=0.001, high=3600.0))
        defaults = Gains()
        for f in fields(Gains):
            text, low, high = GAIN_DOCS[f.name]
            d = descriptor(text, low=low, high=high)
            if f.name == 'antiwindup_strategy':
                d.additional_constraints = 'one of: ' + ', '.join(ANTIWINDUP_STRATEGIES)
                d.type = ParameterType.PARAMETER_STRING
            else:
                d.type = ParameterType.PARAMETER_DOUBLE
            self.declare_parameter(f'gains.{f.name}', getattr(defaults, f.name), d)
        gains = self._gains_from_parameters()
        problems = gains_errors(gains)
        if problems:
            raise ValueError(f'{self.get_name()}: invalid gains: ' + '; '.join(problems))
        self.pid = Pid(gains)
        self._read_timing_parameters()

        # Last good inputs; times in ns of the node clock (sim time aware).
        self._setpoint = None            # (theta_d [rad], theta_dot_d [rad/s])
        self._setpoint_rx_ns = None
        self._state = None               # (theta [rad], theta_dot [rad/s] or None)
        self._state_sample_ns = None     # stamp (or receive time) of that state
        self._state_rx_ns = None
        self._last_step_ns = None        # sample time of the last PID update
        self._safe = True                # publishing the safe output (zero torque)
        self._warned = {}
        self.rejected_counts = {'motor_setpoint': 0, 'motor_states': 0}

        self.command_pub = self.create_publisher(JointState, 'motor_command', 10)
        self._command = JointStateEncoder([self.motor], fields=('effort',))
        self.state_pub, self.pid_state_listeners = on_demand_publisher(
            self, Float64MultiArray, '~/pid_state')
        # Depth 1: a late controller wants the newest sample, not a backlog.
        # raw=True: serialized JointStates, read by vsa_arm_control.wire (cheaper
        # than rclpy's message objects at 1 kHz). The setpoint is polled: taken
        # when a motor state (or the watchdog) needs it, with no executor event
        # per setpoint (ros_common.PolledInputs).
        self._setpoint_sub = self.create_polled_subscription(
            JointState, 'motor_setpoint', self._on_setpoint, latest_value_qos(), raw=True)
        self.create_subscription(JointState, 'motor_states', self._on_state,
                                 latest_value_qos(), raw=True)
        self._timer = None
        self._make_timer()
        on_own_parameters(self, self._owns, self._validate, self._apply)
        self.get_logger().info(
            f'PID for {self.motor}: trigger {self.trigger}, gains {gains}')

    # --- parameters -----------------------------------------------------------

    def _gains_from_parameters(self) -> Gains:
        return gains_with(Gains(), {f.name: self.get_parameter(f'gains.{f.name}').value
                                    for f in fields(Gains)})

    @staticmethod
    def _owns(name):
        return name.startswith('gains.') or name in ('rate', 'state_timeout',
                                                    'setpoint_timeout')

    def _validate(self, changes):
        """The candidate gains as a whole (current values + changes), or a reason."""
        gain_changes = {k[len('gains.'):]: v for k, v in changes.items()
                        if k.startswith('gains.')}
        try:
            candidate = gains_with(self.pid.gains, gain_changes)
        except (KeyError, TypeError, ValueError) as exc:
            return f'rejected, nothing changed: {exc}'
        problems = gains_errors(candidate)
        for name in ('rate', 'state_timeout', 'setpoint_timeout'):
            value = changes.get(name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                problems.append(f'{name}: must be a finite number > 0, got {value}')
        if problems:
            return 'rejected, nothing changed: ' + '; '.join(problems)
        return None

    def _read_timing_parameters(self):
        self._rate = self.get_parameter('rate').value
        self._state_timeout_ns = self.get_parameter('state_timeout').value * 1e9
        self._setpoint_timeout_ns = self.get_parameter('setpoint_timeout').value * 1e9

    def _apply(self, changes):
        self.pid.set_gains(self._gains_from_parameters())
        self._read_timing_parameters()
        if {'rate', 'state_timeout'} & set(changes):
            self._make_timer()
        self.get_logger().info(f'{self.motor}: parameters set: {changes}')

    def _make_timer(self):
        """Control timer (trigger=timer) or stale-input watchdog (every state_timeout / 4,
        at most WATCHDOG_MAX_PERIOD_S: it also takes a setpoint sent while no state flows)."""
        if self._timer is not None:
            self.destroy_timer(self._timer)
        if self.trigger == 'timer':
            period = 1.0 / self._rate
        else:
            period = min(self._state_timeout_ns * 1e-9 / 4.0, WATCHDOG_MAX_PERIOD_S)
        self._timer = self.create_timer(period, self._on_timer)

    # --- input ----------------------------------------------------------------

    @property
    def setpoint(self):
        """The last good (theta_d [rad], theta_dot_d [rad/s]), or None before the first."""
        return self._setpoint

    def _warn(self, key, text):
        """A warning throttled per problem kind (not per call site)."""
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= WARN_PERIOD_S:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _own_entry(self, msg, field, required):
        """This motor's value of JointState ``field``; None when the field is empty
        and not required. Raises ValueError naming the field.

        Only this motor's entry is judged (a NaN for another motor is that
        PID's problem); a name lookup, not a dict of all four, because it runs
        on every motor state at 1 kHz.
        """
        values = getattr(msg, field)
        if len(values) == 0 and not required:
            return None
        names = msg.name
        if len(values) != len(names):
            raise ValueError(f'{field}: {len(values)} values for {len(names)} names')
        if names.count(self.motor) != 1:
            raise ValueError(f'name: {names.count(self.motor)} entries for {self.motor!r} '
                             f'in {list(names)}')
        value = values[names.index(self.motor)]
        if not math.isfinite(value):
            raise ValueError(f'{field}: non-finite value {value} for {self.motor!r}')
        return value

    def _own_sample(self, raw, topic, warn_key, kept):
        """(stamp [ns], position, velocity or None) of this motor from a serialized
        JointState, or None after a throttled warning."""
        try:
            msg = read_joint_state(raw)
            return (msg.stamp_ns, self._own_entry(msg, 'position', required=True),
                    self._own_entry(msg, 'velocity', required=False))
        except ValueError as exc:
            self.rejected_counts[topic] += 1
            self._warn(warn_key, f'{topic} rejected (last good {kept} kept): {exc}')
            return None

    def _on_setpoint(self, raw):
        sample = self._own_sample(raw, 'motor_setpoint', 'setpoint', 'setpoint')
        if sample is None:
            return
        _stamp, position, velocity = sample
        self._setpoint = (position, 0.0 if velocity is None else velocity)
        self._setpoint_rx_ns = clock_ns(self.get_clock())

    def _on_state(self, raw):
        self.take_polled(self._setpoint_sub)
        sample = self._own_sample(raw, 'motor_states', 'state', 'state')
        if sample is None:
            return
        stamp_ns, position, velocity = sample
        rx_ns = clock_ns(self.get_clock())
        self._state = (position, velocity)
        self._state_sample_ns = stamp_ns if stamp_ns > 0 else rx_ns
        self._state_rx_ns = rx_ns
        if self.trigger == 'motor_state':
            self._control(self._state_sample_ns, rx_ns)

    def _on_timer(self):
        self.take_polled(self._setpoint_sub)
        now_ns = clock_ns(self.get_clock())
        if self.trigger == 'timer':
            self._control(now_ns, now_ns)          # dt = tick interval, newest state
        elif not self._state_fresh(now_ns):
            self._control(now_ns, now_ns)          # publishes the safe output

    # --- control --------------------------------------------------------------

    def _state_fresh(self, now_ns):
        return self._state_rx_ns is not None and \
            now_ns - self._state_rx_ns <= self._state_timeout_ns

    def _control(self, sample_ns, now_ns):
        """One PID sample at time ``sample_ns`` [ns] (dt is its difference to the last);
        publish the command, stamped with the motor state it used, and pid_state."""
        if not self._state_fresh(now_ns):
            if self._state_rx_ns is not None:
                self._warn('stale_state', f'motor_states for {self.motor} older than '
                           f'state_timeout: zero torque, integrator reset')
            self._publish_safe(now_ns)
            return
        if self._setpoint is None:
            self._publish_safe(self._state_sample_ns)  # zero torque until a setpoint
            return
        position_d, velocity_d = self._setpoint
        if now_ns - self._setpoint_rx_ns > self._setpoint_timeout_ns:
            self._warn('stale_setpoint', f'motor_setpoint older than setpoint_timeout: '
                       f'holding {self.motor} at {position_d:.4f} rad')
            velocity_d = 0.0
        if sample_ns == self._last_step_ns and not self._safe:
            # The same sample again (joint_sim's lockstep republish while stalled):
            # answer it with the torque already computed for it, no new PID step.
            self._publish(self._state_sample_ns, self.pid.output)
            return
        if self._last_step_ns is None:
            dt = 1.0 / self._rate                   # first sample after a (re)start
        else:
            dt = (sample_ns - self._last_step_ns) * 1e-9
        theta, theta_dot = self._state
        self.pid.update(position_d, theta, dt, velocity_d, theta_dot)
        if self.pid.rejected:
            self._warn('dt', f'{self.motor}: sample skipped, last torque kept: '
                       f'{self.pid.rejected} (motor_states stamps must increase)')
        self._last_step_ns = sample_ns
        self._safe = False
        self._publish(self._state_sample_ns, self.pid.output)

    def _publish_safe(self, stamp_ns):
        if not self._safe:
            self.pid.reset()
        self._safe = True
        self._last_step_ns = None
        self._publish(stamp_ns, 0.0)

    def _publish(self, stamp_ns, torque):
        self.command_pub.publish(self._command.encode(*stamp_parts(stamp_ns), (torque,)))
        if self.pid_state_listeners.count:
            self.state_pub.publish(float_array(self.pid.terms, label=','.join(PID_STATE_FIELDS)))


def main(args=None):
    spin_nodes([MotorPidNode], args)


if __name__ == '__main__':
    main()
