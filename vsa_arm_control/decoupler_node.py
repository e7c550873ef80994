"""The ``decoupler`` node: (q_d, K_d) per joint -> motor setpoints (rclpy wiring).

Subscribes ``joint_setpoint`` (JointState: position q_d, optional velocity),
``stiffness_setpoint`` (Float64MultiArray, NaN = keep), and polls
``joint_states`` (and ``motor_states`` until it starts); publishes
``motor_setpoint`` (JointState: theta_d, theta_dot_d and the feed-forward
torque as effort) and ``decoupler/status``. The runtime stiffness knob is the
``<joint>.stiffness`` parameter; a ``stiffness_setpoint`` message sets those
parameters, so both paths are validated alike. Behaviour: vsa_arm_control.decoupler.

It updates on a timer at ``update_rate``, and at once when a good
joint_setpoint arrives (``update_on_setpoint``, at most once per period), so a
setpoint reaches the motors without waiting for the timer. With
``time_source: joint_states`` its time is the plant's instead: it updates on
the joint_states whose stamp is (0.9 of) a period past the last update's,
with that stamp as its time and the stamp of its motor_setpoint, so a
lockstep run is deterministic without the node taking /clock at all; a
repeated stamp (a stalled lockstep plant republishing) gets the last
motor_setpoint again, in case a PID missed it; it starts on whichever of
joint_states and motor_states completes the pair (both taken on arrival). Before it has
both states it publishes nothing; it starts by holding what it measures.

Inputs are judged against decoupler_config.INPUT_RANGES (names, lengths,
finite, in range); joint_states whose stamp goes back are refused too. A
refused message is counted in ``rejections`` with a throttled warning naming
the topic and field; the last good input stays. A graph check
(vsa_arm_control.graph_watch) warns about a second writer of joint_states or
any other writer of motor_setpoint.

Collision reflex (Decoupler): joint_states.effort (tau_E) feeds it; an event
is logged and published on ``decoupler/collision`` (diagnostic_msgs/
DiagnosticStatus: level WARN, message, values joint, torque_nm, time_s,
reaction, state; and one with state armed, level OK, when the reaction ends);
the Trigger service ``decoupler/rearm`` ends a reaction.
Health on /diagnostics (vsa_arm_control.diagnostics): updates per second
against update_rate, missed updates, the ages of joint_states (stale after
``joint_states_timeout``: ERROR) and joint_setpoint.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from .decoupler import CONFIG_SCHEMA, INPUT_RANGES, STATUS_FIELDS, Decoupler, DecouplerConfig
from .diagnostics import NodeHealth
from .health import Input, LoopHealth
from .equilibrium import stiffness_rejection
from .graph_watch import WriterWatch
from .inputs import Rejections, Throttle, checked_in_order, checked_joint_state
from .model import MODEL_SCHEMA, ArmParams, arm_params_from
from .parameters import Param, Schema
from .plant_clock import REPEAT, UPDATE, WAIT, PlantClock
from .rates import INPUT_LATE_S, LOOP_RATE_HZ
from .ros_common import PolledInputs, clock_ns, float_array, latest_value_qos, \
    on_demand_publisher, read_float_array, read_joint_state, spin_nodes, stamp_parts
from .ros_parameters import declare_schema, watch_parameters
from .wire import JointStateEncoder

THROTTLE_S = 1.0


def node_schema(joints, stiffness_check=None):
    """The decoupler's parameters for these joint names (``<joint>.stiffness`` each)."""
    k_lo, k_hi = ArmParams().stiffness_min, ArmParams().stiffness_max
    own = [Param('joints', list(joints), 'joint names, shoulder first', read_only=True,
                 length=2),
           *(Param(f'{j}.stiffness', 5.0, f'{j} stiffness setpoint K_d (the eq. 12 range)',
                   'N m/rad', low=k_lo, high=k_hi) for j in joints),
           Param('update_rate', LOOP_RATE_HZ, 'update rate', 'Hz', low=1.0, high=5000.0,
                 read_only=True),
           Param('update_on_setpoint', True, 'also update as soon as a joint_setpoint arrives '
                 '(lower latency)', read_only=True),
           Param('time_source', 'node_clock', 'the update\'s time: node_clock (a timer at '
                 'update_rate on the node clock) or joint_states (the plant\'s: an update per '
                 'joint_states a period newer than the last, at its stamp)', read_only=True,
                 choices=('node_clock', 'joint_states')),
           Param('joint_states_timeout', 0.1, 'joint_states older than this: reported stale on '
                 '/diagnostics (the update goes on with the last state)', 's', low=0.001,
                 high=60.0)]
    checks = [stiffness_check] if stiffness_check else []
    return Schema(own, checks) + CONFIG_SCHEMA + MODEL_SCHEMA.prefixed('model.')


class DecouplerNode(PolledInputs, Node):
    """Joint position + stiffness setpoints in, four motor setpoints out."""

    def __init__(self, node_name='decoupler', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self._clock = self.get_clock()
        self.joints = list(self.declare_parameter('joints', ['shoulder', 'elbow']).value)
        self.undeclare_parameter('joints')
        self.schema = node_schema(self.joints,
                                  lambda v: stiffness_problems(self.core, self.joints, v))
        self.core = None
        values = declare_schema(self, self.schema)
        self.motors = [f'{j}_{m}' for j in self.joints for m in ('m1', 'm2')]
        self.core = Decoupler(arm_params_from(values, 'model.'), decoupler_config(values))
        self.core.stiffness_requested = [values[f'{j}.stiffness'] for j in self.joints]
        watch_parameters(self, self.schema, self._apply)
        self.period = 1.0 / values['update_rate']
        on_stamps = values['time_source'] == 'joint_states'
        self.plant_clock = PlantClock(self.period) if on_stamps else None
        self.update_on_setpoint = values['update_on_setpoint'] and not on_stamps
        # the newest accepted states: q, q_dot, tau_E and stamp of joint_states, theta
        self.q = self.dq = self.tau_e = self._stamp_ns = self.theta = None
        self._last_output = None         # the last motor_setpoint (bytes)
        self._update_t = None            # the running update's time [s], while it takes
        self._last_setpoint_update = None
        self.rejections = Rejections(THROTTLE_S)
        self._warnings = Throttle(THROTTLE_S)       # one per kind of warning
        self.create_subscription(JointState, 'joint_setpoint', self._on_joint_setpoint, 10,
                                 raw=True)
        self.create_subscription(Float64MultiArray, 'stiffness_setpoint',
                                 self._on_stiffness_setpoint, 10, raw=True)
        # Latest-value inputs, polled by the update (ros_common.PolledInputs); on the
        # plant's time every joint_states is taken on arrival instead (none may be lost).
        make = self.create_subscription if on_stamps else self.create_polled_subscription
        self._joint_states_sub = make(JointState, 'joint_states', self._on_joint_states,
                                      10 if on_stamps else latest_value_qos(), raw=True)
        self._motor_states_sub = make(JointState, 'motor_states', self._on_motor_states,
                                      latest_value_qos(), raw=True)
        self.motor_pub = self.create_publisher(JointState, 'motor_setpoint', 10)
        self._motor_setpoint = JointStateEncoder(self.motors)
        self.status_pub, self._status_listeners = on_demand_publisher(
            self, Float64MultiArray, 'decoupler/status')
        self.collision_io = CollisionIo(self, self.core, self._now)
        self.writers = WriterWatch(self, {'joint_states': None, 'motor_setpoint': 'own'})
        self.timer = None if on_stamps else self.create_timer(self.period, self._update)
        self.health = NodeHealth(self, LoopHealth(values['update_rate'], [
            Input('joint_states', values['joint_states_timeout'], late=INPUT_LATE_S,
                  source='the plant'), Input('joint_setpoint')]),
            clock=self._now if on_stamps else None)

    # --- parameters ---------------------------------------------------------

    def _apply(self, values, changed):
        self.core.configure(decoupler_config(values), self._now())
        self.health.core.set_timeout('joint_states', values['joint_states_timeout'])
        if any(n.endswith('.stiffness') for n in changed):
            self.core.set_stiffness(self._now(), [values[f'{j}.stiffness'] for j in self.joints])

    # --- inputs -------------------------------------------------------------

    def _now_ns(self):
        return self.plant_clock.now_ns if self.plant_clock else clock_ns(self._clock)

    def _now(self):
        return self._now_ns() * 1e-9

    def _warn(self, text, key=None):
        """A warning throttled per kind (``key``, default the text up to its first ':')."""
        if self._warnings.due(key or text.split(':', 1)[0], time.monotonic()):
            self.get_logger().warning(text)

    def _refuse(self, topic, reason):
        if self.rejections.refuse(topic, reason, time.monotonic()):
            self.get_logger().warning(f'{topic} rejected: {reason}; keeping the last good one')

    def _on_joint_setpoint(self, raw):
        try:
            positions, velocities = joint_setpoint(raw, self.joints, self.core)
        except ValueError as err:
            self._refuse('joint_setpoint', err)
            return
        velocity = [velocities.get(j, 0.0) for j in self.joints] if velocities else None
        self.health.received('joint_setpoint')
        self.core.set_joint_setpoint(self._now(), [positions.get(j) for j in self.joints],
                                     velocity)
        if not self.core.started:
            self._warn('joint_setpoint before the first joint_states/motor_states: kept, '
                       'the arm moves there once it is measured')
            return
        now = time.monotonic()
        if self.update_on_setpoint and (self._last_setpoint_update is None or
                                        now - self._last_setpoint_update >= self.period):
            self._last_setpoint_update = now
            self._update()
            self.timer.reset()          # next tick one full period from now

    def _on_stiffness_setpoint(self, raw):
        try:
            updates = stiffness_updates(raw, self.joints)
        except ValueError as err:
            self._refuse('stiffness_setpoint', err)
            return
        result = self.set_parameters_atomically(updates) if updates else None
        if result is not None and not result.successful:
            self._refuse('stiffness_setpoint', f'stiffness_setpoint.data: {result.reason}')

    def _on_joint_states(self, raw):
        try:
            self._stamp_ns, self.q, self.dq, self.tau_e = joint_sample(raw, self.joints,
                                                                       self._stamp_ns)
        except ValueError as err:
            self._refuse('joint_states', err)
            return
        due = self.plant_clock.tick(self._stamp_ns) if self.plant_clock else WAIT
        self.health.received('joint_states', self._update_t)
        if due == UPDATE:
            self._update()
        elif due == REPEAT and self._last_output is not None:
            self.motor_pub.publish(self._last_output)   # a stalled lockstep plant republished

    def _on_motor_states(self, raw):
        try:
            got = checked_joint_state('motor_states', read_joint_state(raw), self.motors,
                                      INPUT_RANGES['motor_states'])
            self.theta = [got['position'][m] for m in self.motors]
        except ValueError as err:
            self._refuse('motor_states', err)
            return
        if self.plant_clock is not None and self.q is not None and not self.core.started:
            self._update()           # on the plant's time: start as soon as both are in

    # --- the work -----------------------------------------------------------

    def _update(self):
        if self.plant_clock is None:     # one time for the update, its input and its output
            now_ns = self._now_ns()
            self._update_t = now_ns * 1e-9
            self.take_polled(self._joint_states_sub)
            self._update_t = None
        else:                            # the plant's time: the newest joint_states' stamp
            now_ns = self._now_ns()
        self.health.cycle(now_ns * 1e-9)
        if not self.core.started:
            if self.plant_clock is None:
                self.take_polled(self._motor_states_sub)
            if self.q is None or self.theta is None:
                return          # nothing to hold yet: publish nothing rather than a guess
            self.core.start(now_ns * 1e-9, self.q, self.theta)
            self.destroy_subscription(self._motor_states_sub)   # needed no more
            self.get_logger().info(f'holding measured q = {[round(v, 4) for v in self.q]} rad')
        targets, status, timed_out = self.core.update(
            now_ns * 1e-9, self.q, self.dq, self.tau_e,
            self._stamp_ns * 1e-9 if self._stamp_ns else None)
        if self.core.collision.events:
            self.collision_io.report()
        if timed_out:
            self._warn('no joint_setpoint within setpoint_timeout: holding position')
        while self.core.problems:
            self._warn(*reversed(self.core.problems.pop(0)))
        for text in infeasible_warnings(self.joints, status):
            self._warn(text)
        self._last_output = self._motor_setpoint.encode(
            *stamp_parts(now_ns), targets.theta, targets.theta_rate, targets.effort)
        self.motor_pub.publish(self._last_output)
        if self._status_listeners.count:
            self.status_pub.publish(status_message(self.joints, status))


def decoupler_config(values) -> DecouplerConfig:
    """The core's config from the node's parameter values."""
    return DecouplerConfig.from_values({p.name: values[p.name] for p in CONFIG_SCHEMA})


def joint_setpoint(raw, joints, core):
    """({joint: q_d [rad]}, {joint: velocity [rad/s]}) of a serialized joint_setpoint;
    ValueError naming the field when malformed, out of range or beyond the joint limits."""
    got = checked_joint_state('joint_setpoint', read_joint_state(raw), joints,
                              INPUT_RANGES['joint_setpoint'], subset=True)
    reason = core.setpoint_rejection(got['position'], joints)
    if reason:
        raise ValueError(f'joint_setpoint.position: {reason}')
    return got['position'], got.get('velocity', {})


def joint_sample(raw, joints, last_stamp_ns=None):
    """(stamp [ns], q [rad], q_dot [rad/s], tau_E [N m] or None) of a serialized
    joint_states, ``joints`` order; ValueError naming the field when it is malformed, out
    of range or stamped before ``last_stamp_ns``."""
    msg = read_joint_state(raw)
    got = checked_in_order('joint_states', msg, joints, INPUT_RANGES['joint_states'],
                           ('position', 'velocity'))
    effort = got['effort']
    sample = list(got['position']), list(got['velocity']), list(effort) if effort else None
    stamp_ns = msg.stamp_ns
    if last_stamp_ns is not None and stamp_ns < last_stamp_ns:
        raise ValueError(f'joint_states.header.stamp goes back by '
                         f'{(last_stamp_ns - stamp_ns) * 1e-9:.6g} s')
    return (stamp_ns, *sample)


def stiffness_updates(raw, joints):
    """The <joint>.stiffness parameters a serialized stiffness_setpoint sets (NaN = keep);
    ValueError on a wrong length."""
    data = read_float_array(raw)
    if len(data) != len(joints):
        raise ValueError(f'stiffness_setpoint.data: {len(data)} values, expected '
                         f'{len(joints)} ({joints} order; NaN = keep)')
    return [Parameter(f'{j}.stiffness', Parameter.Type.DOUBLE, float(k))
            for j, k in zip(joints, data) if not math.isnan(k)]


def infeasible_warnings(joints, status):
    """A warning per joint whose K_d the present load makes infeasible (not a transient
    raise on the way to a feasible K_d)."""
    for joint, st in zip(joints, status):
        if st.flags & 1 and not st.stiffness_min - 1e-6 <= st.stiffness_requested <= \
                st.stiffness_max + 1e-6:
            low = st.stiffness_requested < st.stiffness_min
            yield (f'{joint}: stiffness {st.stiffness_requested:.3g} N m/rad not feasible '
                   f'under the present load (feasible [{st.stiffness_min:.3g}, '
                   f'{st.stiffness_max:.3g}]); '
                   + (f'raised to {st.stiffness_min:.3g}' if low else
                      f'lowered to {st.stiffness_max:.3g}'))


def stiffness_problems(core, joints, values):
    """K_d outside the model's range, or (policy reject) infeasible under the load."""
    if core is None:
        return []
    reject = values['stiffness_policy'] == 'reject' and core.started
    problems = []
    for j, joint in enumerate(joints):
        interval = core.present_interval(j) if reject else None
        reason = stiffness_rejection(core.params, values[f'{joint}.stiffness'], interval)
        if reason:
            problems.append(f'{joint}.stiffness: {reason}')
    return problems


def status_message(joints, status) -> Float64MultiArray:
    """decoupler/status: STATUS_FIELDS per joint, layout labels say so."""
    rows = [float(v) for st in status for v in st[:len(STATUS_FIELDS)]]
    msg = float_array(rows)
    n = len(STATUS_FIELDS)
    msg.layout.dim = [
        MultiArrayDimension(label='joints:' + ','.join(joints), size=len(joints),
                            stride=len(rows)),
        MultiArrayDimension(label=','.join(STATUS_FIELDS), size=n, stride=n)]
    return msg


class CollisionIo:
    """The collision reflex on ROS: ``decoupler/collision`` events (logged too) and the
    ``decoupler/rearm`` Trigger service."""

    def __init__(self, node, core, now):
        self.node, self.core, self.now = node, core, now
        self.publisher = node.create_publisher(DiagnosticStatus, 'decoupler/collision', 10)
        node.create_service(Trigger, 'decoupler/rearm', self._on_rearm)

    def _on_rearm(self, request, response):
        response.message = self.core.rearm(self.now())
        response.success = True
        self.report()
        return response

    def report(self):
        """Log and publish the core's collision events, then forget them."""
        events, self.core.collision.events = self.core.collision.events, []
        logger = self.node.get_logger()
        for message in map(collision_message, events):
            if message.level == DiagnosticStatus.OK:
                logger.info(message.message)
            else:
                logger.warning(message.message)
            self.publisher.publish(message)


def collision_message(event) -> DiagnosticStatus:
    """decoupler/collision: a ('collision', CollisionEvent) or ('rearmed', how, t) event."""
    if event[0] == 'collision':
        e = event[1]
        values = {'state': 'collided', 'joint': e.joint, 'torque_nm': f'{e.torque:.6g}',
                  'time_s': f'{e.time:.6f}', 'reaction': e.reaction}
        text = (f'collision: {e.joint} external torque {e.torque:+.3g} N m at t = '
                f'{e.time:.3f} s; reaction {e.reaction} until decoupler/rearm'
                + ('' if e.reaction == 'halt' else ' or the release'))
        level = DiagnosticStatus.WARN
    else:
        values = {'state': 'armed', 'how': event[1], 'time_s': f'{event[2]:.6f}'}
        text, level = f'collision reflex re-armed ({event[1]})', DiagnosticStatus.OK
    return DiagnosticStatus(level=level, name='decoupler: collision', message=text,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])


def main(args=None):
    spin_nodes([DecouplerNode], args)


if __name__ == '__main__':
    main()
