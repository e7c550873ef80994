"""Replay a scenario Run on the pure loop (vsa_arm_sim.headless.HeadlessArm).

The same decoupler (its collision reflex included), PIDs and plant as the node
suite, with the suite's timing (vsa_arm_control.rates), stepped as fast as the machine
allows and deterministic. A fresh arm per run starts hanging at rest, as
joint_sim does. Commands act before the step that starts at their time. The
contact force of a step is its largest at the ends of the RK4 sub-steps and
its time in contact is counted in sub-steps (Simulation.contact_peak), so a
short impact is not sampled at the step rate.

``HeadlessBag`` writes what the suite would publish (joint_states,
motor_states, motor_setpoint, joint_stiffness, spring_tension,
decoupler/status, contact_force, /clock and the inputs) into a rosbag2
directory, stamped with simulated time, so a headless run can be looked at
in the same tools as a recorded suite.
"""

import struct

from vsa_arm_control.decoupler import STATUS_FIELDS, DecouplerConfig
from vsa_arm_control.model import JOINTS, MOTORS
from vsa_arm_control.wire import JointStateEncoder
from vsa_arm_sim.headless import HeadlessArm
from vsa_arm_sim.plant import ArmPlant

from ..recording import BagWriter, float_array_cdr
from .definition import Command, Trace

PROGRESS_EVERY = 250      # steps between progress callbacks


def make_arm(run) -> HeadlessArm:
    """A HeadlessArm for ``run``: its decoupler settings and RK4 sub-steps."""
    arm = HeadlessArm(config=DecouplerConfig.from_values(run.decoupler), collision=True)
    arm.sim.substeps = int(run.substeps)
    arm.sim.contact_peak = True          # the contact force at the sub-step rate
    return arm


def set_contact(arm, contact):
    """Switch the floor contact of the arm's plant (state kept)."""
    p = arm.sim.plant
    arm.sim.set_plant(ArmPlant(p.params, contact, p.end_stops, p.payload))
    arm.plant = arm.sim.plant


def apply(arm, command):
    """Give one Command to the arm (stiffness before the setpoint it plans with)."""
    if command.contact is not None:
        set_contact(arm, command.contact)
    if command.stiffness is not None:
        arm.set_stiffness(command.stiffness)
    if command.setpoint is not None:
        reason = arm.set_setpoint(command.setpoint, command.velocity)
        if reason:
            raise ValueError(f'setpoint at t = {command.t:g} s refused: {reason}')
    if command.payload is not None:
        arm.set_payload(command.payload)
    if command.external_torque is not None:
        arm.external = tuple(float(v) for v in command.external_torque)


def run_headless(run, progress=None, bag=None, arm=None) -> Trace:
    """Replay ``run``; ``progress(seconds)`` is called as simulated time goes by, ``bag`` is a
    HeadlessBag (or None), ``arm`` a fresh arm set up for it (default make_arm's).
    Returns the Trace from t = 0."""
    arm = arm or make_arm(run)
    pending = run.timeline()
    pending.reverse()                         # pop() from the end = earliest first
    steps = int(round(run.total_time / arm.dt))
    start_step = int(round(run.settle / arm.dt))
    first = Command(-run.settle, setpoint=tuple(run.start), stiffness=tuple(run.stiffness))
    apply(arm, first)
    if bag is not None:
        bag.command(first, arm)
    rows = []
    done = 0
    for k in range(steps):
        t = (k - start_step) * arm.dt
        while pending and pending[-1].t <= t + 1e-9:
            command = pending.pop()
            apply(arm, command)
            if bag is not None:
                bag.command(command, arm)
        arm.step()
        if bag is not None:
            bag.step(arm)
        if k + 1 >= start_step:
            s0, s1 = arm.status
            out = arm.outputs
            x = arm.x
            rows.append((t + arm.dt, x[0], x[1], x[2], x[3], s0.q_command, s1.q_command,
                         s0.stiffness_effective, s1.stiffness_effective, *out.stiffness,
                         *out.tension, arm.sim.peak_contact_force, arm.sim.contact_time))
        if progress is not None and (k + 1) % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY * arm.dt)
            done += PROGRESS_EVERY
    if progress is not None and steps > done:
        progress((steps - done) * arm.dt)
    return Trace.from_rows(rows, 'headless')


class HeadlessBag:
    """The suite's topics of a headless run, into a BagWriter (names in ``namespace``)."""

    def __init__(self, path, namespace='/vsa_arm', storage='mcap'):
        self.writer = BagWriter(path, storage)
        self.ns = namespace.rstrip('/')
        self.joints = JointStateEncoder(JOINTS)
        self.motors = JointStateEncoder(MOTORS)
        self.setpoint = JointStateEncoder(JOINTS, fields=('position',))
        self.streamed = JointStateEncoder(JOINTS, fields=('position', 'velocity'))
        self._targets = None
        n = len(STATUS_FIELDS)
        self._status_dims = (('joints:' + ','.join(JOINTS), 2, 2 * n),
                             (','.join(STATUS_FIELDS), n, n))

    def _put(self, topic, msgtype, stamp, data):
        name = topic if topic.startswith('/') else f'{self.ns}/{topic}'
        self.writer.write(name, msgtype, stamp, data)

    def step(self, arm):
        """The messages of the step just done (stamped with the arm's time)."""
        stamp = int(round(arm.time * 1e9))
        sec, nsec = divmod(stamp, 1_000_000_000)
        x, out = arm.x, arm.outputs
        js, fa = 'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray'
        self._put('/clock', 'rosgraph_msgs/msg/Clock', stamp, _clock_cdr(sec, nsec))
        self._put('joint_states', js, stamp,
                  self.joints.encode(sec, nsec, x[0:2], x[2:4], out.joint_torque))
        applied = arm.plant.saturate([pid.output for pid in arm.pids])
        self._put('motor_states', js, stamp, self.motors.encode(sec, nsec, x[4:8], x[8:12],
                                                                applied))
        self._put('joint_stiffness', fa, stamp,
                  float_array_cdr(out.stiffness, (('joints', 2, 2),)))
        self._put('spring_tension', fa, stamp,
                  float_array_cdr(out.tension, (('motors', 4, 4),)))
        if arm.plant.contact.enabled:
            self._put('contact_force', fa, stamp,
                      float_array_cdr(out.contact_force, (('xy', 2, 2),)))
        if arm.targets is not self._targets:
            self._targets = t = arm.targets
            self._put('motor_setpoint', js, stamp,
                      self.motors.encode(sec, nsec, t.theta, t.theta_rate, t.effort))
            rows = [float(v) for st in arm.status for v in st[:len(STATUS_FIELDS)]]
            self._put('decoupler/status', fa, stamp, float_array_cdr(rows, self._status_dims))

    def command(self, command, arm):
        """The input messages of one Command."""
        stamp = int(round(arm.time * 1e9))
        sec, nsec = divmod(stamp, 1_000_000_000)
        fa = 'std_msgs/msg/Float64MultiArray'
        if command.stiffness is not None:
            self._put('stiffness_setpoint', fa, stamp, float_array_cdr(command.stiffness))
        if command.setpoint is not None:
            data = self.setpoint.encode(sec, nsec, command.setpoint) if command.velocity is None \
                else self.streamed.encode(sec, nsec, command.setpoint, command.velocity)
            self._put('joint_setpoint', 'sensor_msgs/msg/JointState', stamp, data)
        if command.payload is not None:
            self._put('payload', fa, stamp, float_array_cdr(command.payload))
        if command.external_torque is not None:
            self._put('external_torque', fa, stamp, float_array_cdr(command.external_torque))

    def close(self):
        self.writer.close()


def _clock_cdr(sec, nsec):
    """Serialized rosgraph_msgs/Clock."""
    return b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nsec)
