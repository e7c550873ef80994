"""``vsa_arm_launch``: start the vsa_arm suite (simulated arm by default).

    vsa_arm_launch                      # decoupler, 4 x motor_pid, joint_sim in /vsa_arm
    vsa_arm_launch --demo               # ... and move the arm through a few poses
    vsa_arm_launch --single-process     # all nodes in one process, one executor
    vsa_arm_launch --params-file my.yaml --quiet

``launch``/``launch_ros`` are not on PyPI, so this is plain Python. Each node
runs as ``python -m <module> --ros-args -r __ns:=... -r __node:=...
--params-file ...``, exactly what ``ros2 run vsa_arm <exe>`` would be given.

Node death policy (``--on-exit``): ``stop`` (default) stops every node when
any one exits, then exits non-zero: a control loop with a missing piece is not
safe to leave running (a dead PID leaves its motor without torque; a dead
plant or drive bridge leaves the PIDs blind). ``restart`` restarts a node that
exits up to ``--max-restarts`` times (for simulation sessions), then stops all.

Signals: SIGINT/SIGTERM stop the suite: each node gets SIGINT (its clean
shutdown), then SIGTERM after ``--stop-timeout`` s, then SIGKILL. Children also
get SIGTERM if the launcher itself dies (PR_SET_PDEATHSIG), so none is left
behind.

Discovery: ROS_DOMAIN_ID is honoured (or ``--domain-id``). Unless
ROS_AUTOMATIC_DISCOVERY_RANGE is already set, it defaults to LOCALHOST; to run
across machines set ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (same domain id on
every machine).
"""

import argparse
from dataclasses import dataclass, field
import importlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
import yaml

from .config import NAMESPACE, find_params_file
from .model import JOINTS, MOTORS
from .ros_common import EXECUTOR_ENV, PolledInputs, float_array, joint_state, latest_value_qos, \
    make_executor


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: where its class lives and what it is called."""

    name: str                   # node name, e.g. 'shoulder_m1_pid'
    module: str                 # python module with main() and the Node class
    cls: str                    # Node subclass in that module
    parameters: dict = field(default_factory=dict)   # overrides of the params file

    def command(self, namespace, params_files):
        """argv of this node as its own process (later params files win)."""
        argv = [sys.executable, '-m', self.module, '--ros-args',
                '-r', f'__ns:={namespace}', '-r', f'__node:={self.name}']
        for path in params_files:
            argv += ['--params-file', str(path)]
        return argv

    def create(self, context, namespace):
        """The node in this process (the context carries the params file)."""
        node_cls = getattr(importlib.import_module(self.module), self.cls)
        overrides = [Parameter(k, value=v) for k, v in self.parameters.items()]
        return node_cls(node_name=self.name, context=context, namespace=namespace,
                        parameter_overrides=overrides)


def control_nodes():
    """The hardware-independent part: decoupler and one PID per motor."""
    return [NodeSpec('decoupler', 'vsa_arm_control.decoupler_node', 'DecouplerNode')] + [
        NodeSpec(f'{m}_pid', 'vsa_arm_control.motor_pid_node', 'MotorPidNode', {'motor': m})
        for m in MOTORS]


def plant_nodes():
    """What closes the loop: the simulated arm (the hardware bridge will go here)."""
    return [NodeSpec('joint_sim', 'vsa_arm_sim.joint_sim_node', 'JointSimNode')]


def suite():
    return control_nodes() + plant_nodes()


# --- watching the arm ---------------------------------------------------------

DEMO_POSES = (  # (q_shoulder, q_elbow [rad], K_shoulder, K_elbow [N m/rad]), 4 s each
    (0.6, 0.3, 6.0, 4.0),
    (1.0, -0.4, 8.0, 3.0),
    (0.3, 0.6, 4.0, 6.0),
    (0.0, 0.0, 5.0, 5.0),
)


class SuiteMonitor(PolledInputs, Node):
    """Prints a one-line status (q, K per joint) and optionally runs the demo.

    Its inputs are polled (ros_common.PolledInputs): the newest joint_states and
    joint_stiffness are taken when a line is printed or a demo pose is sent,
    not handled at the sim's 1 kHz.
    """

    def __init__(self, context, namespace, demo=False, quiet=False):
        super().__init__('vsa_arm_launch', namespace=namespace, context=context)
        self.q = None
        self.k = None
        self.tty = sys.stdout.isatty()
        if not quiet or demo:   # --quiet without --demo listens to nothing: no load
            self.create_polled_subscription(
                JointState, 'joint_states', self._on_joint_states, latest_value_qos())
        if not quiet:
            self.create_polled_subscription(
                Float64MultiArray, 'joint_stiffness',
                lambda m: setattr(self, 'k', list(m.data)), latest_value_qos())
            self.create_timer(0.25 if self.tty else 2.0, self._print_status)
        if demo:
            self.setpoint_pub = self.create_publisher(JointState, 'joint_setpoint', 10)
            self.stiffness_pub = self.create_publisher(Float64MultiArray, 'stiffness_setpoint', 10)
            self.demo_index = 0
            self.create_timer(4.0, self._demo_step)

    def _on_joint_states(self, msg):
        by_name = dict(zip(msg.name, msg.position))
        self.q = [by_name.get(j, math.nan) for j in JOINTS]

    def line(self):
        if self.q is None:
            return 'waiting for joint_states ...'
        parts = []
        for j, joint in enumerate(JOINTS):
            k = f'{self.k[j]:5.2f}' if self.k and len(self.k) > j else '  -  '
            parts.append(f'{joint} q={self.q[j]:+.3f} rad K={k} N m/rad')
        return ' | '.join(parts)

    def _take_inputs(self):
        for subscription in self.polled_subscriptions:
            self.take_polled(subscription)

    def _print_status(self):
        self._take_inputs()
        if self.tty:
            sys.stdout.write('\r' + self.line().ljust(78))
        else:
            sys.stdout.write(self.line() + '\n')
        sys.stdout.flush()

    def _demo_step(self):
        self._take_inputs()
        if self.setpoint_pub.get_subscription_count() == 0 or self.q is None:
            return  # the decoupler is not up yet; try on the next tick
        qs, qe, ks, ke = DEMO_POSES[self.demo_index % len(DEMO_POSES)]
        self.demo_index += 1
        self.stiffness_pub.publish(float_array([ks, ke]))
        self.setpoint_pub.publish(joint_state(JOINTS, [qs, qe]))
        if not self.tty:
            self.get_logger().info(f'demo: q_d = ({qs}, {qe}) rad, K_d = ({ks}, {ke}) N m/rad')


# --- running -------------------------------------------------------------------

class Stop(Exception):
    """Raised by the signal handlers to leave the main loop."""


def _on_signal(signum, _frame):
    raise Stop(signal.Signals(signum).name)


def _die_with_parent():
    """Child pre-exec: get SIGTERM if the launcher dies (Linux), own process group."""
    os.setpgrp()
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def overrides_file(overrides, namespace):
    """A params file with {node name: {parameter: value}} under each full node name.

    ``-p name:=value`` would lose against a node-specific entry of the main
    file (rcl: /ns/node beats the wildcard a bare -p becomes); a second
    ``--params-file`` with node-specific entries wins, being later.
    """
    doc = {f'{namespace.rstrip("/")}/{node}': {'ros__parameters': dict(values)}
           for node, values in overrides.items() if values}
    handle = tempfile.NamedTemporaryFile('w', prefix='vsa_arm_overrides_', suffix='.yaml',
                                         delete=False)
    with handle:
        yaml.safe_dump(doc, handle)
    return handle.name


class ProcessSuite:
    """One OS process per node, supervised."""

    def __init__(self, specs, namespace, params_file, on_exit, max_restarts, stop_timeout):
        self.specs = {s.name: s for s in specs}
        self.namespace = namespace
        self.overrides = overrides_file({s.name: s.parameters for s in specs}, namespace)
        self.params_files = [params_file, self.overrides]
        self.on_exit = on_exit
        self.max_restarts = max_restarts
        self.stop_timeout = stop_timeout
        self.procs = {}
        self.restarts = {name: 0 for name in self.specs}

    def start(self, name=None):
        for spec in ([self.specs[name]] if name else self.specs.values()):
            self.procs[spec.name] = subprocess.Popen(
                spec.command(self.namespace, self.params_files), preexec_fn=_die_with_parent)

    def poll(self):
        """Apply the node death policy; returns an exit code once the suite must stop."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is None:
                continue
            if self.on_exit == 'restart' and self.restarts[name] < self.max_restarts:
                self.restarts[name] += 1
                print(f'\n[vsa_arm_launch] {name} exited with {code}; restart '
                      f'{self.restarts[name]}/{self.max_restarts}', file=sys.stderr)
                self.start(name)
                return None
            print(f'\n[vsa_arm_launch] {name} exited with {code}; stopping the suite',
                  file=sys.stderr)
            return 1
        return None

    def stop(self):
        """Stop every child (see stop_processes) and remove the overrides file."""
        stop_processes(self.procs.values(), self.stop_timeout)
        os.unlink(self.overrides)


def stop_processes(procs, grace=5.0):
    """SIGINT, then SIGTERM after ``grace`` s, then SIGKILL; returns when all are gone."""
    procs = list(procs)
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs if p.poll() is None]
        for proc in alive:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.02)
        if all(p.poll() is not None for p in procs):
            return


def build_in_process(context, namespace, specs=None):
    """Create the suite's nodes in one process (used by --single-process and tests)."""
    return [spec.create(context, namespace) for spec in (specs or suite())]


def parse_args(argv=None):
    parser = argparse.ArgumentParser(
        prog='vsa_arm_launch', description=__doc__.split('\n\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='See the module docstring / README for the node death policy and signals.')
    parser.add_argument('--params-file', help='ROS params file (default: the installed '
                        'config/vsa_arm.yaml)')
    parser.add_argument('--namespace', default=NAMESPACE)
    parser.add_argument('--single-process', action='store_true',
                        help='all nodes in this process on one executor')
    parser.add_argument('--demo', action='store_true',
                        help='move the arm through a few poses and stiffnesses, 4 s each')
    parser.add_argument('--quiet', action='store_true', help='no live status line')
    parser.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID for the whole suite')
    parser.add_argument('--executor', choices=('events', 'single'),
                        help=f'executor for every node (default: ${EXECUTOR_ENV} or events)')
    parser.add_argument('--on-exit', choices=('stop', 'restart'), default='stop',
                        help='when a node exits: stop everything (default) or restart it')
    parser.add_argument('--max-restarts', type=int, default=3)
    parser.add_argument('--stop-timeout', type=float, default=5.0,
                        help='seconds a node gets to shut down on SIGINT')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='stop after this many seconds (0 = run until Ctrl-C)')
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    if args.executor:
        os.environ[EXECUTOR_ENV] = args.executor
    params_file = args.params_file or str(find_params_file())
    namespace = args.namespace

    context = rclpy.context.Context()
    executor = None
    nodes = []
    processes = None
    code = 0
    try:
        signal.signal(signal.SIGINT, _on_signal)
        signal.signal(signal.SIGTERM, _on_signal)
        rclpy.init(args=['--ros-args', '--params-file', params_file], context=context,
                   signal_handler_options=SignalHandlerOptions.NO)
        executor = make_executor(context)
        if args.single_process:
            nodes = build_in_process(context, namespace)
        else:
            processes = ProcessSuite(suite(), namespace, params_file, args.on_exit,
                                     args.max_restarts, args.stop_timeout)
            processes.start()
        nodes.append(SuiteMonitor(context, namespace, demo=args.demo, quiet=args.quiet))
        for node in nodes:
            executor.add_node(node)
        mode = 'one process' if args.single_process else f'{len(suite())} processes'
        print(f'[vsa_arm_launch] {len(suite())} nodes in {namespace} ({mode}), '
              f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}, params {params_file}; '
              'Ctrl-C stops', file=sys.stderr)
        end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            if processes is not None:
                failed = processes.poll()
                if failed is not None:
                    code = failed
                    break
    except Stop as stop:
        print(f'\n[vsa_arm_launch] {stop}: stopping', file=sys.stderr)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if processes is not None:
            processes.stop()
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if sys.stdout.isatty():
            print()
    return code


if __name__ == '__main__':
    sys.exit(main())
