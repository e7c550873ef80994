"""The ``decoupler`` node: (q_d, K_d) per joint -> motor angle setpoints (eq. 15).

Subscribes ``joint_setpoint`` (JointState), ``stiffness_setpoint``
(Float64MultiArray, NaN = keep), ``joint_states`` and ``motor_states``;
publishes ``motor_setpoint`` (JointState: theta_d, theta_dot_d and, as effort,
the static spring load Rs F_i each motor must hold) and ``decoupler/status``.
The runtime stiffness knob is the ``<joint>.stiffness`` parameter; a
``stiffness_setpoint`` message sets those parameters, so both paths are
validated alike.

When it works: on a timer at ``rate`` (500 Hz), and also at once when a good
joint_setpoint arrives (``update_on_setpoint``, default true), at most once
per period (a setpoint stream faster than ``rate`` waits for the timer, so
the update rate stays about ``rate``). An update on a setpoint advances the
slew limits by the time since the last update (<= one period) and restarts
the timer, so the next tick comes one full period later with dt = 1/rate:
both triggers move q_d and K_d at the same rate in wall time. The other
inputs only store their message. The measured states are polled: the update
takes the newest one (best effort, depth 1; no executor event per message,
ros_common.PolledInputs) and parses it (or rejects it if bad), so a
joint_states stream faster than the decoupler costs little. ``motor_states``
is only read until the first update (the measured stiffness the decoupler
starts from); then that subscription is dropped.

Measured (``python benchmarks/run.py``, 10 s each; the decoupler and a bare
rclpy relay each in its own process on the EventsExecutor, both fed the same
joint_setpoint stream toggling at ~213 Hz; 2-core machine),
joint_setpoint -> motor_setpoint [us]:

    design                       decoupler p50/p99   relay p50/p99   ratio p50
    timer only (500 Hz)            1432 / 2455         485 /  935      2.95
    timer + update on setpoint      697 / 1197         625 / 1141      1.12

JointStates come in and go out serialized (vsa_arm_control.wire), which
pays for most of Decoupler.update (~50 us per call, ``pure_costs``).
"""

import math
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .decoupler import Decoupler, DecouplerConfig, FLAG_HOLDING, POLICIES, \
    stiffness_of_motors, stiffness_rejection
from .ros_common import PolledInputs, clock_ns, declare_model_parameters, descriptor, \
    float_array, latest_value_qos, named_values, on_demand_publisher, on_own_parameters, \
    read_joint_state, spin_nodes, stamp_parts
from .wire import JointStateEncoder

STATUS_FIELDS = ('q_command', 'stiffness_requested', 'stiffness_effective',
                 'stiffness_min', 'stiffness_max', 'flags')
CONFIG_PARAMETERS = ('gravity_compensation', 'stiffness_policy', 'max_position_rate',
                     'max_stiffness_rate', 'position_correction_gain',
                     'position_correction_limit', 'damping_ratio')
THROTTLE_S = 1.0


class DecouplerNode(PolledInputs, Node):
    """Joint position + stiffness setpoints in, four motor angle setpoints out."""

    def __init__(self, node_name='decoupler', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self.model = declare_model_parameters(self)
        self.joints = list(self.declare_parameter(
            'joints', ['shoulder', 'elbow'],
            descriptor('joint names, shoulder first (read-only)', read_only=True)).value)
        if len(self.joints) != 2 or len(set(self.joints)) != 2:
            raise ValueError(f'joints: need two distinct names, got {self.joints}')
        self.motors = [f'{j}_{m}' for j in self.joints for m in ('m1', 'm2')]

        defaults = DecouplerConfig()
        k_lo, k_hi = self.model.stiffness_min, self.model.stiffness_max
        for joint in self.joints:
            self.declare_parameter(f'{joint}.stiffness', 5.0, descriptor(
                f'{joint} stiffness setpoint K_d [N m/rad] (eq. 12 range)', low=k_lo, high=k_hi))
        self.declare_parameter('gravity_compensation', defaults.gravity_compensation, descriptor(
            'feed the 2-link gravity torque forward into eq. 15'))
        self.declare_parameter('stiffness_policy', defaults.stiffness_policy, descriptor(
            'infeasible stiffness under the current load: nearest (raise/lower to the '
            'feasible interval, reported) or reject (refuse the request)',
            additional=f'one of {POLICIES}'))
        self.declare_parameter('max_position_rate', defaults.max_position_rate, descriptor(
            'slew limit on q_d [rad/s]', low=1e-3, high=100.0))
        self.declare_parameter('max_stiffness_rate', defaults.max_stiffness_rate, descriptor(
            'slew limit on K_d [N m/rad/s]', low=1e-3, high=1000.0))
        self.declare_parameter('position_correction_gain', defaults.position_correction_gain,
                               descriptor('outer integral gain on q_d - q [1/s] (0 = off)',
                                          low=0.0, high=100.0))
        self.declare_parameter('position_correction_limit', defaults.position_correction_limit,
                               descriptor('clamp of the outer position correction [rad]',
                                          low=0.0, high=1.0))
        self.declare_parameter('damping_ratio', defaults.damping_ratio, descriptor(
            'joint damping ratio added by moving the equilibrium against the measured '
            'joint velocity (0 = passive damping only)', low=0.0, high=2.0))
        rate = self.declare_parameter('rate', 500.0, descriptor(
            'update rate [Hz] (read-only)', read_only=True, low=1.0, high=5000.0)).value
        self.declare_parameter('command_timeout', 0.0, descriptor(
            'seconds without a joint_setpoint before holding the commanded position '
            '(0 = setpoints latch forever)', low=0.0, high=3600.0))
        self.update_on_setpoint = self.declare_parameter('update_on_setpoint', True, descriptor(
            'also update as soon as a joint_setpoint arrives, not only on the timer '
            '(lower latency; read-only)', read_only=True)).value

        self.core = Decoupler(self.model, self._config_from({}))
        self.stiffness_target = [self.get_parameter(f'{j}.stiffness').value
                                 for j in self.joints]
        self.command_timeout = self.get_parameter('command_timeout').value
        self.q_requested = {}   # joint -> latest good q_d [rad]
        self.q_measured = None
        self.dq_measured = None
        self.theta_measured = None
        self.last_setpoint_ns = None    # node clock [ns] of the last good joint_setpoint
        self.holding = False
        self.dt = 1.0 / rate
        self._last_update = None        # time.monotonic() of the last published update
        self._last_setpoint_update = None   # ... of the last update run by a setpoint
        self._joint_states_raw = None   # latest unparsed joint_states / motor_states
        self._motor_states_raw = None

        on_own_parameters(self, self._owns, self._validate, self._apply)
        # JointStates come in serialized (raw=True) and go out as bytes, through
        # vsa_arm_control.wire: cheaper than rclpy message objects at these rates.
        self.create_subscription(JointState, 'joint_setpoint', self._on_joint_setpoint, 10,
                                 raw=True)
        self.create_subscription(Float64MultiArray, 'stiffness_setpoint',
                                 self._on_stiffness_setpoint, 10)
        # Latest-value inputs, polled: the update takes the newest state (depth 1,
        # never a backlog: a stale joint velocity destabilises the damping
        # injection), with no executor event per message (ros_common.PolledInputs).
        self._joint_states_sub = self.create_polled_subscription(
            JointState, 'joint_states', self._on_joint_states, latest_value_qos(), raw=True)
        self._motor_states_sub = self.create_polled_subscription(
            JointState, 'motor_states', self._on_motor_states, latest_value_qos(), raw=True)
        self.motor_pub = self.create_publisher(JointState, 'motor_setpoint', 10)
        self._motor_setpoint = JointStateEncoder(self.motors)
        self.status_pub, self._status_listeners = on_demand_publisher(
            self, Float64MultiArray, 'decoupler/status')
        self.timer = self.create_timer(self.dt, self._on_timer)

    # --- parameters ---------------------------------------------------------

    def _owns(self, name):
        return name in CONFIG_PARAMETERS or name == 'command_timeout' or \
            name in {f'{j}.stiffness' for j in self.joints}

    def _config_from(self, changes):
        values = {n: changes.get(n, self.get_parameter(n).value) for n in CONFIG_PARAMETERS}
        return DecouplerConfig(**values)

    def _load_now(self):
        """Load torque per joint at the current command (None before the first state)."""
        if not self.core.ready:
            return [None, None]
        return list(self.core.load_torques(self.core.q_command))

    def _validate(self, changes):
        config = self._config_from(changes)
        problems = config.validate()
        reject_infeasible = config.stiffness_policy == 'reject'
        loads = self._load_now()
        for j, joint in enumerate(self.joints):
            name = f'{joint}.stiffness'
            if name in changes:
                reason = stiffness_rejection(
                    self.model, changes[name], loads[j] if reject_infeasible else None)
                if reason:
                    problems.append(f'{name}: {reason}')
        timeout = changes.get('command_timeout', 0.0)
        if not (isinstance(timeout, float) and math.isfinite(timeout) and timeout >= 0.0):
            problems.append(f'command_timeout: must be a finite number >= 0 s, got {timeout!r}')
        return '; '.join(problems) or None

    def _apply(self, changes):
        self.core.config = self._config_from(changes)
        for j, joint in enumerate(self.joints):
            if f'{joint}.stiffness' in changes:
                self.stiffness_target[j] = changes[f'{joint}.stiffness']
        self.command_timeout = changes.get('command_timeout', self.command_timeout)

    # --- inputs -------------------------------------------------------------

    def _warn(self, text):
        self.get_logger().warning(text, throttle_duration_sec=THROTTLE_S)

    def _on_joint_setpoint(self, raw):
        try:
            msg = read_joint_state(raw)
            requested = named_values(msg.name, msg.position, self.joints, 'joint_setpoint.position')
        except ValueError as err:
            self._warn(f'joint_setpoint rejected: {err}; keeping the last good setpoint')
            return
        if not requested:
            self._warn('joint_setpoint rejected: no joint names')
            return
        self.q_requested.update(requested)
        self.last_setpoint_ns = clock_ns(self.get_clock())
        self.holding = False
        if self.update_on_setpoint:
            now = time.monotonic()
            if self._last_setpoint_update is None or \
                    now - self._last_setpoint_update >= self.dt:
                elapsed = self.dt if self._last_update is None else now - self._last_update
                self._last_setpoint_update = now
                self._update(min(elapsed, self.dt))
                self.timer.reset()          # next tick one full period from now

    def _on_stiffness_setpoint(self, msg):
        data = list(msg.data)
        if len(data) != len(self.joints):
            self._warn(f'stiffness_setpoint rejected: {len(data)} values, expected '
                       f'{len(self.joints)} ({self.joints} order; NaN = keep)')
            return
        updates = [Parameter(f'{j}.stiffness', Parameter.Type.DOUBLE, float(k))
                   for j, k in zip(self.joints, data) if not math.isnan(k)]
        if not updates:
            return
        result = self.set_parameters_atomically(updates)
        if not result.successful:
            self._warn(f'stiffness_setpoint rejected: {result.reason}')

    def _on_joint_states(self, raw):
        self._joint_states_raw = raw

    def _on_motor_states(self, raw):
        if not self.core.ready:
            self._motor_states_raw = raw

    def _parse_joint_states(self, raw):
        try:
            msg = read_joint_state(raw)
            values = named_values(msg.name, msg.position, msg.name, 'joint_states.position')
            q = [values[j] for j in self.joints]
            dq = None
            if msg.velocity:
                rates = named_values(msg.name, msg.velocity, msg.name, 'joint_states.velocity')
                dq = [rates[j] for j in self.joints]
            self.q_measured, self.dq_measured = q, dq
        except (ValueError, KeyError) as err:
            self._warn(f'joint_states rejected: {err}')

    def _parse_motor_states(self, raw):
        try:
            msg = read_joint_state(raw)
            values = named_values(msg.name, msg.position, msg.name, 'motor_states.position')
            self.theta_measured = [values[m] for m in self.motors]
        except (ValueError, KeyError) as err:
            self._warn(f'motor_states rejected: {err}')

    # --- the work -----------------------------------------------------------

    def _on_timer(self):
        self._update()

    def _update(self, dt=None):
        """One update: slew by dt [s] (default 1/rate), decouple, publish."""
        self.take_polled(self._joint_states_sub)
        if self._joint_states_raw is not None:
            self._parse_joint_states(self._joint_states_raw)
            self._joint_states_raw = None
        if not self.core.ready:
            self.take_polled(self._motor_states_sub)
            if self._motor_states_raw is not None:
                self._parse_motor_states(self._motor_states_raw)
                self._motor_states_raw = None
            if self.q_measured is None or self.theta_measured is None:
                return  # nothing to hold yet: publish nothing rather than a guess
            th = self.theta_measured
            self.core.reset(self.q_measured, [stiffness_of_motors(self.model, th[0], th[1]),
                                              stiffness_of_motors(self.model, th[2], th[3])])
            self.get_logger().info(
                f'holding measured position q = {[round(q, 4) for q in self.q_measured]} rad')
            # Needed no more: drop the full-rate subscription (CPU per message).
            self.destroy_subscription(self._motor_states_sub)
            self.q_hold = list(self.core.q_command)
        if self.q_requested and self.command_timeout > 0.0 and not self.holding:
            age = (clock_ns(self.get_clock()) - self.last_setpoint_ns) * 1e-9
            if age > self.command_timeout:
                self.holding = True
                self.q_hold = list(self.core.q_command)
                self.q_requested = {}
                self._warn(f'no joint_setpoint for {age:.2f} s > command_timeout: '
                           'holding the commanded position')
        # Joints never commanded (or timed out) hold where they were.
        q_target = [self.q_requested.get(j, self.q_hold[i]) for i, j in enumerate(self.joints)]
        out = self.core.update(self.dt if dt is None else dt, q_target,
                               self.stiffness_target, self.q_measured,
                               self.dq_measured)
        if any(out.flags):
            for j, joint in enumerate(self.joints):
                if out.flags[j]:
                    lo, hi = out.stiffness_interval[j]
                    self._warn(f'{joint}: stiffness {self.stiffness_target[j]:.3g} N m/rad '
                               f'not feasible under {out.load_torque[j]:.3g} N m load '
                               f'(feasible [{lo:.3g}, {hi:.3g}]); using '
                               f'{out.stiffness_effective[j]:.3g}')
        self.motor_pub.publish(self._motor_setpoint.encode(
            *stamp_parts(clock_ns(self.get_clock())), out.theta, out.theta_rate,
            out.motor_load_torque))
        self._last_update = time.monotonic()
        if self._status_listeners.count:      # ~30 us a message: only while subscribed
            self.status_pub.publish(self._status(out))

    def _status(self, out):
        rows = []
        for j in range(len(self.joints)):
            flags = int(out.flags[j]) | (FLAG_HOLDING if self.holding else 0)
            rows += [out.q_command[j], self.stiffness_target[j], out.stiffness_effective[j],
                     *out.stiffness_interval[j], float(flags)]
        msg = float_array(rows)
        n = len(STATUS_FIELDS)
        msg.layout.dim = [
            MultiArrayDimension(label='joints:' + ','.join(self.joints),
                                size=len(self.joints), stride=len(rows)),
            MultiArrayDimension(label=','.join(STATUS_FIELDS), size=n, stride=n)]
        return msg


def main(args=None):
    spin_nodes([DecouplerNode], args)


if __name__ == '__main__':
    main()
