"""joint_sim: the simulated 2-DOF arm as a ROS 2 node (thin wrapper on plant/integrator).

Steps vsa_arm_sim.plant with the fused RK4 of vsa_arm_sim.integrator.

Subscribes (relative to the namespace, /vsa_arm in the suite):
  motor_command   sensor_msgs/JointState, name ⊆ motors, effort = tau_M [N m];
                  commands from several messages merge by name. A motor whose
                  last command is older than ``command_timeout`` [s] gets zero
                  torque, as a disabled drive would. Free-running, the commands
                  are polled: taken at each step, with no executor event per
                  message, best effort (matches any publisher); lockstep,
                  reliable, each one handled on arrival.
  external_torque std_msgs/Float64MultiArray, disturbance torque per joint
                  [N m]; stays in force until the next message.
Publishes, once per simulation step:
  joint_states    JointState shoulder, elbow: q [rad], q' [rad/s], effort = tau_E [N m]
  motor_states    JointState shoulder_m1..elbow_m2: theta [rad], theta' [rad/s],
                  effort = applied tau_M after saturation [N m]
  joint_stiffness Float64MultiArray, actual K per joint [N m/rad] (eq. 12 when taut)
  spring_tension  Float64MultiArray, F per spring in motors order [N]
  contact_force   Float64MultiArray [F_x, F_y] on the tip [N] (only while contact.enabled)
  /clock          rosgraph_msgs/Clock, simulated time (only with publish_clock)
Service: ~/reset (std_srvs/Trigger): back to the ``initial.*`` state.

Modes:
  free-running (default): a wall timer at ``rate`` [Hz] advances 1/rate s of
    simulated time per tick (``substeps`` RK4 sub-steps). Stamps are the node
    clock, or the simulated time when ``publish_clock`` is on.
  lockstep: no timer stepping. The sim advances exactly one step (1/rate s)
    as soon as it holds a command from every motor received since the previous
    step, then publishes the new states stamped with the simulated time (and
    /clock). Controllers that answer each motor_states message with one
    command close the loop deterministically and as fast as the CPU allows.
    While no step happens for ``lockstep_republish_period`` [s] the current
    state is republished with its unchanged stamp, so a late-starting
    controller is woken up; a consumer that integrates per message should skip
    a repeated stamp. command_timeout is not used in lockstep.
Simulated time is steps * (1/rate) since start; ~/reset restores the state,
not the time (so /clock never jumps back).
"""

from dataclasses import replace
import math
import time

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import IntegerRange, ParameterType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from vsa_arm_control.ros_common import PolledInputs, clock_ns, declare_model_parameters, \
    descriptor, float_array, latest_value_qos, named_values, on_demand_publisher, \
    on_own_parameters, read_joint_state, spin_nodes, stamp_parts
from vsa_arm_control.wire import JointStateEncoder
from .integrator import Simulation
from .plant import ArmPlant, ContactParams, JOINTS, MOTORS, initial_state

RUNTIME_PARAMETERS = ('substeps', 'command_timeout', 'initial.joint_positions',
                      'initial.motor_positions', 'contact.enabled', 'contact.height',
                      'contact.stiffness', 'contact.damping')
THROTTLE_S = 2.0


def validate(values: dict):
    """Reason the runtime parameter values are unacceptable, or None (pure)."""
    if 'substeps' in values:
        n = values['substeps']
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 1000:
            return f'substeps: must be an integer in [1, 1000], got {n!r}'
    if 'command_timeout' in values:
        t = values['command_timeout']
        if not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0.0:
            return f'command_timeout: must be a finite number of seconds > 0, got {t!r}'
    for name, size in (('initial.joint_positions', 2), ('initial.motor_positions', 4)):
        if name in values:
            v = list(values[name])
            if len(v) != size or not all(math.isfinite(e) for e in v):
                return f'{name}: must be {size} finite angles [rad], got {v!r}'
    if 'contact.enabled' in values and not isinstance(values['contact.enabled'], bool):
        return f'contact.enabled: must be a bool, got {values["contact.enabled"]!r}'
    fields = {k[len('contact.'):]: v for k, v in values.items()
              if k.startswith('contact.') and k != 'contact.enabled'}
    if fields:
        errors = replace(ContactParams(), **fields).validation_errors()
        if errors:
            return '; '.join(errors)
    return None


class JointSimNode(PolledInputs, Node):
    """The simulated arm: motor torques in, joint and motor states out."""

    def __init__(self, node_name='joint_sim', *, context=None, **kwargs):
        super().__init__(node_name, context=context, **kwargs)
        self.params = declare_model_parameters(self)
        d = descriptor
        self.rate = self.declare_parameter('rate', 1000.0, d(
            'simulation steps per second [Hz]; each advances 1/rate s', read_only=True,
            low=1.0, high=20000.0)).value
        self.lockstep = self.declare_parameter('lockstep', False, d(
            'step once per full set of motor commands instead of on a wall timer',
            read_only=True)).value
        self.publish_clock = self.declare_parameter('publish_clock', False, d(
            'publish the simulated time on /clock and stamp with it', read_only=True)).value
        self.republish_period = self.declare_parameter('lockstep_republish_period', 0.2, d(
            'lockstep: republish the unchanged state after this long without a step [s]',
            read_only=True, low=0.001, high=60.0)).value
        substeps_d = d('RK4 sub-steps per simulation step (more for a stiff contact)')
        substeps_d.integer_range = [IntegerRange(from_value=1, to_value=1000, step=1)]
        self.declare_parameter('substeps', 1, substeps_d)
        self.declare_parameter('command_timeout', 0.25, d(
            'a motor command older than this [s] is dropped (zero torque)', low=1e-3, high=3600.0))
        arr = d('initial joint angles q [rad] (shoulder, elbow), used at start and ~/reset')
        arr.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        self.declare_parameter('initial.joint_positions', [0.0, 0.0], arr)
        arr = d('initial motor angles theta [rad] (motors order), used at start and ~/reset')
        arr.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        self.declare_parameter('initial.motor_positions', [0.0, 0.0, 0.0, 0.0], arr)
        c = ContactParams()
        self.declare_parameter('contact.enabled', c.enabled, d(
            'a frictionless floor under the tip (spring-damper, pushes only)'))
        self.declare_parameter('contact.height', c.height, d(
            'floor height y [m], shoulder axis at 0, up positive (hanging tip at -0.55 m)'))
        self.declare_parameter('contact.stiffness', c.stiffness, d(
            'floor normal stiffness k [N/m]'))
        self.declare_parameter('contact.damping', c.damping, d(
            'Hunt-Crossley damping c [N s/m^2]: damper force c * depth * depth rate'))

        current = {n: self.get_parameter(n).value for n in RUNTIME_PARAMETERS}
        reason = validate(current)
        if reason:
            raise ValueError(f'{self.get_name()}: {reason}')
        self.command_timeout = float(current['command_timeout'])
        self.sim = Simulation(ArmPlant(self.params, self._contact(current)), dt=1.0 / self.rate,
                              substeps=current['substeps'], x0=self._initial(current))
        self._period_ns = 1e9 / self.rate
        self._clock_steps = 0                  # never reset: simulated time since start
        self._commands = {}                     # motor -> (tau_M [N m], receipt monotonic [s])
        self._fresh = set()                     # lockstep: motors commanded since the last step
        self._external = (0.0, 0.0)
        self._applied = (0.0, 0.0, 0.0, 0.0)
        self._last_step_wall = time.monotonic()

        on_own_parameters(self, lambda n: n in RUNTIME_PARAMETERS, validate, self._apply)
        # The two states go out as bytes (vsa_arm_control.wire), commands come in raw.
        self.pub_joints = self.create_publisher(JointState, 'joint_states', 10)
        self.pub_motors = self.create_publisher(JointState, 'motor_states', 10)
        self._joint_states_out = JointStateEncoder(JOINTS)
        self._motor_states_out = JointStateEncoder(MOTORS)
        # Diagnostics: published on every step while subscribed, skipped otherwise.
        self.pub_stiffness = on_demand_publisher(self, Float64MultiArray, 'joint_stiffness')
        self.pub_tension = on_demand_publisher(self, Float64MultiArray, 'spring_tension')
        self.pub_contact = on_demand_publisher(self, Float64MultiArray, 'contact_force')
        self.pub_clock = self.create_publisher(Clock, '/clock', 10) if self.publish_clock else None
        if self.lockstep:    # a full set of commands triggers the step: none may be lost
            self.create_subscription(JointState, 'motor_command', self._on_command, 10,
                                     raw=True)
            self._command_sub = None
        else:                # the timer's step takes what has arrived (4 motors)
            self._command_sub = self.create_polled_subscription(
                JointState, 'motor_command', self._on_command, latest_value_qos(10), raw=True)
        self.create_subscription(Float64MultiArray, 'external_torque', self._on_external, 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        if self.lockstep:
            self.create_timer(self.republish_period, self._on_idle)
        else:
            self.create_timer(1.0 / self.rate, self._on_timer)
        self._publish()
        self.get_logger().info(
            f'joint_sim: {self.rate:g} Hz, {self.sim.substeps} RK4 sub-steps, '
            f'{"lockstep" if self.lockstep else "free-running"}'
            f'{", publishing /clock" if self.publish_clock else ""}')

    # --- parameters ----------------------------------------------------------

    def _contact(self, values):
        return ContactParams(enabled=bool(values['contact.enabled']),
                             height=float(values['contact.height']),
                             stiffness=float(values['contact.stiffness']),
                             damping=float(values['contact.damping']))

    @staticmethod
    def _initial(values):
        return initial_state(values['initial.joint_positions'], values['initial.motor_positions'])

    def _apply(self, changes):
        current = {n: self.get_parameter(n).value for n in RUNTIME_PARAMETERS}
        if 'command_timeout' in changes:
            self.command_timeout = float(current['command_timeout'])
        if 'substeps' in changes:
            self.sim.substeps = int(current['substeps'])
        if any(n.startswith('initial.') for n in changes):
            self.sim.x0 = self._initial(current)      # takes effect on ~/reset
        if any(n.startswith('contact.') for n in changes):
            x, steps, x0 = self.sim.x, self.sim.steps, self.sim.x0
            self.sim = Simulation(ArmPlant(self.params, self._contact(current)), self.sim.dt,
                                  self.sim.substeps, x0)
            self.sim.x, self.sim.steps = x, steps

    # --- inputs --------------------------------------------------------------

    def _on_command(self, raw: bytes):
        try:
            msg = read_joint_state(raw)
            values = named_values(msg.name, msg.effort, MOTORS, field='effort')
        except ValueError as err:
            self.get_logger().warning(f'motor_command rejected: {err}',
                                      throttle_duration_sec=THROTTLE_S)
            return
        now = time.monotonic()
        for name, effort in values.items():
            self._commands[name] = (float(effort), now)
        if self.lockstep:
            self._fresh.update(values)
            if len(self._fresh) == len(MOTORS):
                self._step()

    def _on_external(self, msg: Float64MultiArray):
        data = list(msg.data)
        if len(data) != len(JOINTS) or not all(math.isfinite(v) for v in data):
            self.get_logger().warning(
                f'external_torque rejected: data must be {len(JOINTS)} finite torques [N m] '
                f'(joints {list(JOINTS)}), got {data}', throttle_duration_sec=THROTTLE_S)
            return
        self._external = tuple(float(v) for v in data)

    def _motor_torques(self):
        if self.lockstep:
            return tuple(self._commands[m][0] for m in MOTORS)
        oldest = time.monotonic() - self.command_timeout
        out = []
        for m in MOTORS:
            cmd = self._commands.get(m)
            out.append(cmd[0] if cmd is not None and cmd[1] >= oldest else 0.0)
        return tuple(out)

    # --- stepping ------------------------------------------------------------

    def _on_timer(self):
        # An overloaded EventsExecutor delivers the missed ticks of a late timer
        # back to back (cf. rclcpp#2771). Stepping on each would advance the plant
        # several periods with no controller callback in between, i.e. a
        # multi-step loop delay, which destabilises the closed loop. Skip ticks
        # closer than half a period to the last step: when the machine cannot
        # keep up, simulated time runs slower than wall time instead.
        if time.monotonic() - self._last_step_wall < 0.5 / self.rate:
            return
        self._step()

    def _on_idle(self):
        if time.monotonic() - self._last_step_wall >= self.republish_period:
            self._publish()

    def _step(self):
        if self._command_sub is not None:
            self.take_polled(self._command_sub)
        torques = self._motor_torques()
        x = self.sim.step(torques + self._external)
        self._fresh.clear()
        self._clock_steps += 1
        self._last_step_wall = time.monotonic()
        if not all(math.isfinite(v) for v in x):
            self.get_logger().error(
                'simulation diverged (contact too stiff for the substeps?); '
                'reset to the initial state', throttle_duration_sec=THROTTLE_S)
            self.sim.reset()
        self._applied = self.sim.plant.saturate(torques)
        self._publish()

    def _publish(self):
        x = self.sim.x
        out = self.sim.plant.outputs(x)
        if self.lockstep or self.publish_clock:
            sec, nanosec = stamp_parts(round(self._clock_steps * self._period_ns))
        else:
            sec, nanosec = stamp_parts(clock_ns(self.get_clock()))
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        self.pub_joints.publish(
            self._joint_states_out.encode(sec, nanosec, x[0:2], x[2:4], out.joint_torque))
        self.pub_motors.publish(
            self._motor_states_out.encode(sec, nanosec, x[4:8], x[8:12], self._applied))
        # The control loop needs only the two states above; the diagnostic
        # outputs cost a message build + serialisation each (~40 us), so they
        # are published on every step while someone listens and skipped otherwise.
        for (pub, listeners), values, label, wanted in (
                (self.pub_stiffness, out.stiffness, 'joints', True),
                (self.pub_tension, out.tension, 'motors', True),
                (self.pub_contact, out.contact_force, 'xy', self.sim.plant.contact.enabled)):
            if wanted and listeners.count:
                pub.publish(float_array(values, label))

    def _on_reset(self, request, response):
        self.sim.reset()
        if self._command_sub is not None:
            self.take_polled(self._command_sub)   # commands from before the reset: dropped
        self._commands.clear()
        self._fresh.clear()
        self._applied = (0.0, 0.0, 0.0, 0.0)
        self._publish()
        q, th = self.sim.x[0:2], self.sim.x[4:8]
        response.success = True
        response.message = (f'reset to q = {[round(v, 6) for v in q]} rad, '
                            f'theta = {[round(v, 6) for v in th]} rad')
        return response


def main(args=None):
    spin_nodes([JointSimNode], args)


if __name__ == '__main__':
    main()
