"""motor_pid: one motor's position PID (rclpy wiring around vsa_arm_control.motor_control).

Run one per motor, e.g. as ``/vsa_arm/shoulder_m1_pid``:

    motor_pid --ros-args -r __ns:=/vsa_arm -r __node:=shoulder_m1_pid -p motor:=shoulder_m1

Topics (relative to the namespace):
  sub  motor_setpoint  sensor_msgs/JointState  position theta_d [rad], velocity theta_dot_d
                                               [rad/s], effort = feed-forward torque [N m];
                                               polled: taken when a motor state arrives
  sub  motor_states    sensor_msgs/JointState  theta [rad], theta_dot [rad/s] (optional)
  pub  motor_command   sensor_msgs/JointState  name [motor], effort [tau_M, N m]; stamp =
                                               the motor state it answers
  pub  ~/pid_state     std_msgs/Float64MultiArray  PID_STATE_FIELDS (only while subscribed)
  pub  /diagnostics    diagnostic_msgs/DiagnosticArray  answers per second against
                                               1 / first_sample_dt, missed states, the
                                               ages of motor_states (stale: ERROR) and
                                               motor_setpoint (stale: WARN)

The PID runs on each motor state (a loop closed at the plant's rate wants no
timer's extra wait), and a watchdog every state_timeout / 4 (at most 50 ms)
notices a stale state. All behaviour is in MotorController. Before its first
setpoint it sends no command at all (the plant treats the motor as disabled,
as it would the zero torque the controller holds then), so a lockstep plant
waits for the controllers to be up before its first step. Its own motor's
entry of each input is judged against motor_control.INPUT_RANGES; a refused
message is counted (``rejections``) with a throttled warning naming the
topic and field. A graph check (vsa_arm_control.graph_watch) warns about a
second writer of motor_setpoint or motor_states, or a fifth of motor_command.
"""

import math
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .diagnostics import NodeHealth
from .graph_watch import WriterWatch
from .health import WARN, Input, LoopHealth
from .inputs import Rejections, Throttle
from .motor_control import INPUT_RANGES, MotorController
from .parameters import Param, Schema
from .plant_clock import PlantClock
from .rates import INPUT_LATE_S, LOOP_PERIOD_S
from .ros_common import PolledInputs, float_array, latest_value_qos, \
    on_demand_publisher, read_joint_state, spin_nodes, stamp_parts
from .ros_parameters import PidParameters, declare_schema, watch_parameters
from .wire import JointStateEncoder

PID_STATE_FIELDS = ('error', 'p', 'i', 'd', 'output', 'feedforward', 'unsaturated')
WARN_PERIOD_S = 2.0
WATCHDOG_MAX_PERIOD_S = 0.05

SCHEMA = Schema([
    Param('motor', 'shoulder_m1', 'the motor this PID drives (its name in motor_setpoint '
          'and motor_states)', read_only=True),
    Param('motor_state_timeout', 0.1, 'motor_states older than this: stop commanding (the '
          'plant treats the motor as disabled)', 's', low=0.001, high=60.0),
    Param('motor_setpoint_timeout', 1.0, 'motor_setpoint older than this: hold it with '
          'theta_dot_d = 0', 's', low=0.001, high=3600.0),
    Param('time_source', 'node_clock', 'the PID\'s time: node_clock, or motor_states (the '
          'plant\'s: the newest state\'s stamp; for a lockstep plant, where nothing goes '
          'stale then and the plant names a missing answer)', read_only=True,
          choices=('node_clock', 'motor_states')),
    Param('first_sample_dt', LOOP_PERIOD_S, 'dt of the first PID sample after a (re)start: '
          'the plant\'s step period', 's',
          low=1e-5, high=1.0),
], [lambda v: [] if v['motor'] else ['motor: must not be empty']])


class MotorPidNode(PolledInputs, Node):
    """PID from (motor_setpoint, motor_states) to motor_command for one motor."""

    def __init__(self, node_name='motor_pid', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        values = declare_schema(self, SCHEMA)
        self.motor = values['motor']
        self.plant_clock = PlantClock() if values['time_source'] == 'motor_states' else None
        self.control = MotorController()
        self._clock_now = self.get_clock().handle.get_now     # ros_common.clock_ns, bound once
        self._watchdog = None
        # Its own log names a stale state already (MotorController.problems): log=False.
        self.health = NodeHealth(self, LoopHealth(1.0 / values['first_sample_dt'], [
            Input('motor_states', values['motor_state_timeout']),
            Input('motor_setpoint', values['motor_setpoint_timeout'], WARN, late=INPUT_LATE_S,
                  source='decoupler')]), log=False, log_late=True,
            clock=(lambda: self._now_ns() * 1e-9) if self.plant_clock else None)
        self._configure(values, {'*'})
        self.gains = PidParameters(self, self.control.pid)
        watch_parameters(self, SCHEMA, self._configure)
        self.rejections = Rejections(WARN_PERIOD_S)
        self._state_entry = OwnEntry('motor_states', self.motor)
        self._setpoint_entry = OwnEntry('motor_setpoint', self.motor)
        self._setpoint_sample = None        # taken, not applied yet (_take_setpoint)
        self._warnings = Throttle(WARN_PERIOD_S)    # one per kind of warning
        self.writers = WriterWatch(self, {'motor_setpoint': None, 'motor_states': None,
                                          'motor_command': None})

        self.command_pub = self.create_publisher(JointState, 'motor_command', 10)
        self._command = JointStateEncoder([self.motor], fields=('effort',))
        self.state_pub, self.pid_state_listeners = on_demand_publisher(
            self, Float64MultiArray, '~/pid_state')
        # Serialized JointStates in (vsa_arm_control.wire); the setpoint is polled.
        self._setpoint_sub = self.create_polled_subscription(
            JointState, 'motor_setpoint', self._on_setpoint, latest_value_qos(), raw=True)
        self.create_subscription(JointState, 'motor_states', self._on_state,
                                 latest_value_qos(), raw=True)
        self.get_logger().info(f'PID for {self.motor}, gains {self.control.pid.gains}')

    def _configure(self, values, changed):
        self.control.configure(values['motor_state_timeout'], values['motor_setpoint_timeout'],
                               values['first_sample_dt'])
        self.health.core.set_timeout('motor_states', values['motor_state_timeout'])
        self.health.core.set_timeout('motor_setpoint', values['motor_setpoint_timeout'])
        if 'motor_state_timeout' in changed or changed == {'*'}:
            if self._watchdog is not None:
                self.destroy_timer(self._watchdog)
            period = min(values['motor_state_timeout'] / 4.0, WATCHDOG_MAX_PERIOD_S)
            self._watchdog_period_ns = period * 1e9
            self._watchdog = self.create_timer(period, self._on_watchdog)

    def _now_ns(self):
        return self.plant_clock.now_ns if self.plant_clock else self._clock_now().nanoseconds

    def _warn(self, key, text):
        """A warning throttled per problem kind."""
        if self._warnings.due(key, time.monotonic()):
            self.get_logger().warning(f'{self.motor}: {text}')

    @property
    def rejected_counts(self):
        return {t: self.rejections.counts.get(t, 0) for t in INPUT_RANGES}

    def _refuse(self, topic, exc):
        """Count a refused message; a warning, throttled per topic."""
        if self.rejections.refuse(topic, exc, time.monotonic()):
            self.get_logger().warning(f'{self.motor}: {topic} rejected, last good kept: {exc}')

    def _on_setpoint(self, raw):
        # Polled: the callback that took it applies the newest good one (_take_setpoint).
        try:
            self._setpoint_sample = self._setpoint_entry.read(raw)
        except ValueError as exc:
            self._refuse('motor_setpoint', exc)

    def _take_setpoint(self, now_ns):
        """Take what waits on motor_setpoint; the newest good one is the setpoint from now_ns."""
        self.take_polled(self._setpoint_sub)
        sample = self._setpoint_sample
        if sample is not None:
            self._setpoint_sample = None
            _, position, velocity, effort = sample
            self.control.set_setpoint(now_ns, position, velocity or 0.0, effort or 0.0)
            self.health.received('motor_setpoint', now_ns * 1e-9)

    def _on_state(self, raw):
        try:
            sample = self._state_entry.read(raw)
        except ValueError as exc:
            self._refuse('motor_states', exc)
            sample = None
        if sample is not None and self.plant_clock:
            self.plant_clock.tick(sample[0])   # the plant's time, before the setpoint is taken
        now_ns = self._now_ns()                # one time for the setpoint and the state
        self._take_setpoint(now_ns)
        if sample is None:
            return
        control = self.control
        command = control.on_state(now_ns, sample[0], sample[1], sample[2])
        if control.setpoint_value is not None:    # before the first: no command at all
            self.command_pub.publish(self._command.encode(*stamp_parts(command.stamp_ns),
                                                          (command.torque,)))
        if self.pid_state_listeners.count:
            self.state_pub.publish(float_array(control.pid.terms,
                                               label=','.join(PID_STATE_FIELDS)))
        t = now_ns * 1e-9
        self.health.received('motor_states', t)
        self.health.cycle(t)
        if control.problems:
            self._report()

    def _on_watchdog(self):
        now_ns = self._now_ns()
        if self.plant_clock is None and self.control.state_fresh(now_ns,
                                                                 self._watchdog_period_ns):
            return          # states flow: each one already did all of this
        if self.plant_clock is None or self.plant_clock.now_ns:   # plant time: once it has one
            self._take_setpoint(now_ns)
        self.control.on_watchdog(now_ns)
        self.health.check()
        self._report()

    def _report(self):
        while self.control.problems:
            self._warn(*self.control.problems.pop(0))


_DECODED = {}     # topic -> (bytes, JointStateData): the last message decoded


def shared_decode(topic, raw):
    """read_joint_state(raw), decoded once for all the PIDs of a process: each of them
    reads the same motor_states and motor_setpoint bytes, one after the other."""
    last = _DECODED.get(topic)
    if last is not None and last[0] == raw:
        return last[1]
    msg = read_joint_state(raw)
    _DECODED[topic] = (raw, msg)
    return msg


def own_entries(msg, name, ranges=None, topic=''):
    """``name``'s (position, velocity, effort) in a JointState; None for an empty velocity
    or effort (position is required). Raises ValueError naming the field: a length
    mismatch, not exactly one entry for ``name``, a non-finite value or one outside
    ``ranges[field]`` (a Bound). Only this entry is judged (a NaN for another motor is
    that PID's problem), by index: it runs at the loop rate, twice per state, so the
    texts are built only for a refusal."""
    names = msg.name
    n = len(names)
    i = names.index(name) if name in names else -1
    if i < 0 or name in names[i + 1:]:
        raise ValueError(f'{topic + "." if topic else ""}name: {names.count(name)} entries '
                         f'for {name!r} in {list(names)}')
    out = []
    for field, values in (('position', msg.position), ('velocity', msg.velocity),
                          ('effort', msg.effort)):
        if not values and field != 'position':
            out.append(None)
            continue
        if len(values) != n:
            raise ValueError(f'{_where(topic, field)}: {len(values)} values for {n} names')
        value = values[i]
        bound = ranges.get(field) if ranges else None
        if not math.isfinite(value):
            raise ValueError(f'{_where(topic, field)}: non-finite value {value} for {name!r}')
        if bound is not None and not bound.low <= value <= bound.high:
            raise ValueError(bound.problem(_where(topic, field), name, value))
        out.append(value)
    return out


def _where(topic, field):
    return f'{topic}.{field}' if topic else field


class OwnEntry:
    """One motor's entry of a serialized JointState topic, checked against INPUT_RANGES.

    ``read(raw)`` -> (stamp [ns], position, velocity or None, effort or None), or
    ValueError naming the problem (own_entries). A message with the names last
    accepted is checked by index: its lengths, and each value against its bound,
    which also refuses NaN and inf (the bounds are finite). Any other message, and
    any refusal, goes through own_entries, so the reasons are its own.
    """

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, topic, motor):
        self.topic, self.motor = topic, motor
        self.ranges = INPUT_RANGES[topic]
        bounds = [self.ranges[field] for field in self.FIELDS]
        if not all(math.isfinite(b.low) and math.isfinite(b.high) for b in bounds):
            raise ValueError(f'{topic}: the index check needs finite bounds')
        self._bounds = tuple(x for b in bounds for x in (b.low, b.high))
        self._names = None          # the names of the last accepted message
        self._index = -1            # the motor's index in them

    def read(self, raw):
        msg = shared_decode(self.topic, raw)
        names = msg.name
        if names == self._names:
            i, n = self._index, len(names)
            position, velocity, effort = msg.position, msg.velocity, msg.effort
            p_low, p_high, v_low, v_high, e_low, e_high = self._bounds
            if len(position) == n and p_low <= position[i] <= p_high and (
                    not velocity or len(velocity) == n and v_low <= velocity[i] <= v_high) \
                    and (not effort or len(effort) == n and e_low <= effort[i] <= e_high):
                return (msg.stamp_ns, position[i], velocity[i] if velocity else None,
                        effort[i] if effort else None)
        position, velocity, effort = own_entries(msg, self.motor, self.ranges, self.topic)
        self._names, self._index = names, names.index(self.motor)
        return msg.stamp_ns, position, velocity, effort


def main(args=None):
    spin_nodes([MotorPidNode], args)


if __name__ == '__main__':
    main()
