"""``vsa_arm_launch``: start the vsa_arm suite (simulated arm by default).

    vsa_arm_launch                      # decoupler, 4 x motor_pid, estimator, joint_sim
    vsa_arm_launch --demo               # ... and move the arm through a few poses
    vsa_arm_launch --single-process     # all nodes in one process, one executor
    vsa_arm_launch --lockstep           # on the simulator's clock, as fast as it goes
    vsa_arm_launch --params-file my.yaml --quiet
    vsa_arm_launch --hardware           # the rig's drives through hardware_bridge
    vsa_arm_launch --hardware --simulated-drives   # ... simulated by drive_sim

``--hardware`` and its options: vsa_arm_bringup.launch_hardware.

``launch``/``launch_ros`` are not on PyPI, so this is plain Python.

Processes (vsa_arm_bringup.suite.process_groups): by default two, ``control``
(decoupler, the four motor_pid nodes and the estimator on one executor) and ``plant``
(joint_sim, or with --hardware the hardware_bridge, and drive_sim in a third,
``drives``); ``--single-process`` runs every node in the launcher's own
process, ``--process-per-node`` one process each. A process is ``python -m
vsa_arm_bringup.node_group --node NAME=MODULE:CLASS ... --ros-args -r
__ns:=... --params-file ...``. The node death policy (``--on-exit``), the
start and stop order and ``--realtime`` are vsa_arm_bringup.supervise's.

``--lockstep``: the whole suite on the simulator's clock (suite.lockstep):
joint_sim steps once every PID has answered its newest state and publishes
/clock; the decoupler, the PIDs and the estimator run on the stamps of the
states they work on, any other node with use_sim_time (timers and timeouts
in simulated time); one process unless a layout is given, where the run is
deterministic (two runs give the same joint_states to the last bit).

One suite per domain and namespace: the launcher refuses to start when
another vsa_arm_launch on this machine holds the same ROS_DOMAIN_ID and
namespace, or when a node of the suite (decoupler, a PID, joint_sim,
vsa_arm_launch) of that namespace shows up within ``--discovery-wait`` s
(default 1 s: a running suite answers a new participant within tens of ms
here, and Fast DDS announces a new one five times in its first 0.5 s; the
wait ends at the first such node); it names what it saw and how to choose
another domain or namespace. The node processes import their modules
meanwhile (--hold, vsa_arm_bringup.node_group) and start ROS only after it.

Signals: SIGINT/SIGTERM stop the suite: each node gets SIGINT (its clean
shutdown), then SIGTERM after ``--stop-timeout`` s, then SIGKILL. Children also
get SIGTERM if the launcher itself dies (PR_SET_PDEATHSIG), so none is left
behind. Once the suite starts, the launcher's own stop is taken between spins
(supervise.StopSignals), never inside a callback; a second signal stops at once.

``--record DIR`` (vsa_arm_bringup.recording): each topic from when the
launcher has discovered its publisher, which for one process can come
seconds after another (DDS discovers each pair of processes on its own);
the launcher says when it starts each batch of topics, and at the stop how
many messages the bag holds, naming any node it never discovered and any
messages DDS reported lost.

Discovery: ROS_DOMAIN_ID is honoured (or ``--domain-id``). An unset or empty
ROS_AUTOMATIC_DISCOVERY_RANGE becomes LOCALHOST (vsa_arm_bringup.environment);
to run across machines set ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (same
domain id on every machine).

The status line and ``--demo`` go through an ArmClient on the launcher's own
node, whose inputs are polled (taken when a line is printed or a pose is
sent, not handled at the loop rate); every wait of that client also checks
the node processes, so a death is reported within one spin step.

Health (vsa_arm_bringup.watch): the launcher reads /diagnostics. The status
line shows the plant's achieved loop rate and real-time factor; missed
cycles and a simulation slower than real time (after the plant's first
second, which holds the start) are logged, at most every 10 s; a node
whose reports stop for ``--stall-timeout`` s, or that names a stale input
for twice that, gets the death policy (``stalled``).
"""

import argparse
import importlib
import math
import os
import signal
import socket
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vsa_arm_control.config import NAMESPACE, find_params_file
from vsa_arm_control.model import JOINTS
from vsa_arm_control.ros_common import EXECUTOR_ENV, PolledInputs, bounded_teardown, \
    make_executor, release_hardware

from .client import ArmClient, ArmError
from .environment import DOMAIN_ID, default_discovery_range, domain_id
from . import launch_hardware as hardware
from .monitor import DiagnosticsListener, loop_text
from .suite import LAUNCHER_NODE, LAYOUTS, build_in_process, lockstep, plant_nodes, \
    process_groups, suite
from .supervise import InProcessSuite, ProcessSuite, Stop, StopSignals, apply_policy, report, \
    set_realtime
from .watch import SuiteWatch

CONFLICT_WAIT = 1.0      # s of discovery in which a running suite must show up
STALL_TIMEOUT = 3.0      # s of silence on /diagnostics that make a node stalled
REALTIME_PRIORITY = 10   # SCHED_FIFO priority of --realtime
DEMO_PERIOD = 4.0        # s per demo pose
DEMO_POSES = (  # (q_shoulder, q_elbow [rad], K_shoulder, K_elbow [N m/rad])
    (0.6, 0.3, 6.0, 4.0),
    (1.0, -0.4, 8.0, 3.0),
    (0.3, 0.6, 4.0, 6.0),
    (0.0, 0.0, 5.0, 5.0),
)


class SuiteFailed(Exception):
    """A node died or stalled and the policy says stop; args[0] is the exit code."""


class MonitorNode(PolledInputs, Node):
    """The launcher's own node: ArmClient streams on it are polled."""

    def __init__(self, context, namespace):
        super().__init__(LAUNCHER_NODE, namespace=namespace, context=context)


class Dashboard:
    """The status line (q, K per joint, the loop) and the --demo poses, through an ArmClient."""

    def __init__(self, client, watch, demo=False, quiet=False):
        self.client = client
        self.watch = watch
        self.demo = demo
        self.quiet = quiet
        self.tty = sys.stdout.isatty()
        self.period = 0.25 if self.tty else 2.0
        self.next_line = self.next_pose = 0.0
        self.pose = 0

    def line(self):
        q, k = self.client.positions(), self.client.stiffness() or {}
        if q is None:
            return 'waiting for joint_states ...'
        return ' | '.join(
            [f'{j} q={q.get(j, math.nan):+.3f} K=' + (f'{k[j]:5.2f}' if j in k else '  -  ')
             for j in JOINTS] + [loop_text(self.watch)])

    def tick(self):
        now = time.monotonic()
        if not self.quiet and now >= self.next_line:
            self.next_line = now + self.period
            sys.stdout.write('\r' + self.line().ljust(79) if self.tty else self.line() + '\n')
            sys.stdout.flush()
        for warning in self.watch.warnings(now):
            report(warning)
        if self.demo and now >= self.next_pose:
            self.next_pose = now + (self._demo_step() or 0.25)

    def _demo_step(self):
        """Send the next pose once the suite is ready; returns the time to the next one."""
        if not self.client.is_ready():
            return None
        qs, qe, ks, ke = DEMO_POSES[self.pose % len(DEMO_POSES)]
        self.pose += 1
        try:
            for result in self.client.set_stiffness(dict(zip(JOINTS, (ks, ke)))):
                if not result.successful:
                    report(f'demo: stiffness refused: {result.reason}')
            self.client.send_setpoint(dict(zip(JOINTS, (qs, qe))))
        except ArmError as e:
            report(f'demo: {e}')
        if not self.tty:
            report(f'demo: q_d = ({qs}, {qe}) rad, K_d = ({ks}, {ke}) N m/rad')
        return DEMO_PERIOD


def _realtime_self(priority):
    refused = set_realtime(0, priority)
    if refused:
        report(f'--realtime: SCHED_FIFO not permitted ({refused}); running with the normal '
               f'scheduler')


def claim_suite(namespace):
    """This machine's claim on (ROS_DOMAIN_ID, namespace): a bound abstract unix
    socket, released when the process ends; None if another launcher holds it."""
    if not sys.platform.startswith('linux'):
        return True   # no abstract sockets: the graph check alone decides
    claim = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        claim.bind(f'\0vsa_arm_launch domain={domain_id()} namespace={namespace.rstrip("/")}')
    except OSError:
        claim.close()
        return None
    return claim


def running_suite_nodes(client, timeout=CONFLICT_WAIT, specs=()):
    """Nodes of a suite already running in the client's namespace, seen within
    ``timeout`` s (our own launcher node left out, a second one kept)."""
    wanted = {client.resolve_node(n) for n in [LAUNCHER_NODE, *(s.name for s in suite()),
                                               *(s.name for s in specs)]}
    return client.spin_until(lambda: [n for n in client.node_names() if n in wanted],
                             timeout) or []


def refusal(namespace, seen):
    what = f'nodes of it are up: {", ".join(seen)}' if seen else \
        'another vsa_arm_launch on this machine runs it'
    return (f'a vsa_arm suite already runs in namespace {namespace} on '
            f'{DOMAIN_ID}={domain_id()} ({what}). Stop it, or start this one on another '
            f'domain (--domain-id N or {DOMAIN_ID}=N) or namespace (--namespace /other)')


def hardware_text(args, specs):
    """', hardware (simulated drives), position mode' for the start line."""
    if not args.hardware:
        return ''
    mode = next(s.parameters['command_mode'] for s in specs if s.name == 'hardware_bridge')
    return f', hardware{" (simulated drives)" if args.simulated_drives else ""}, {mode} mode'


def parse_args(argv=None):
    parser = argparse.ArgumentParser(
        prog='vsa_arm_launch', description=__doc__.split('\n\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='See the module docstring / README for the node death policy and signals.')
    parser.add_argument('--params-file', help='ROS params file (default: the installed '
                        'config/vsa_arm.yaml)')
    parser.add_argument('--namespace', default=NAMESPACE)
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument('--layout', choices=LAYOUTS,
                        help='processes: two (control + plant, the default), single, per-node')
    layout.add_argument('--single-process', dest='layout', action='store_const',
                        const='single', help='all nodes in this process on one executor '
                        '(the default with --lockstep)')
    layout.add_argument('--process-per-node', dest='layout', action='store_const',
                        const='per-node', help='one process per node')
    parser.add_argument('--lockstep', action='store_true',
                        help='run on the simulator\'s clock (/clock, use_sim_time), '
                             'deterministic in one process, as fast as the machine allows')
    parser.add_argument('--realtime', nargs='?', type=int, const=REALTIME_PRIORITY,
                        metavar='PRIORITY', help='run the node processes under SCHED_FIFO '
                        f'(default priority {REALTIME_PRIORITY}; needs root or CAP_SYS_NICE). '
                        'Other processes then get only what the loop leaves: on a 2-core '
                        'machine the loop takes most of one core')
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
    parser.add_argument('--stall-timeout', type=float, default=STALL_TIMEOUT, metavar='S',
                        help='a node silent on /diagnostics this long, or naming a stale '
                             'input for twice this long, is stalled (default %(default)s)')
    parser.add_argument('--discovery-wait', type=float, default=CONFLICT_WAIT, metavar='S',
                        help='seconds to look for a suite already running in the '
                             'namespace before starting (default: %(default)s)')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='stop after this many seconds (0 = run until Ctrl-C)')
    parser.add_argument('--record', metavar='DIR',
                        help="record the suite's topics into the rosbag2 directory DIR "
                             '(vsa_arm_bringup.recording; closed on Ctrl-C/SIGTERM)')
    hardware.add_arguments(parser)
    args = parser.parse_args(argv)
    problem = hardware.check_arguments(args)
    if problem:
        parser.error(problem)
    return args


def main(argv=None):
    args = parse_args(argv)
    try:
        default_discovery_range()
    except ValueError as bad:
        report(str(bad))
        return 2
    if args.domain_id is not None:
        os.environ[DOMAIN_ID] = str(args.domain_id)
    if args.executor:
        os.environ[EXECUTOR_ENV] = args.executor
    params_file = args.params_file or str(find_params_file())
    namespace = args.namespace
    claim = claim_suite(namespace)
    if claim is None:
        report(refusal(namespace, []))
        return 1

    layout = args.layout or ('single' if args.lockstep else 'two')
    params_files = [params_file]
    if args.hardware:
        specs, hardware_file = hardware.hardware_specs(args, layout, domain_id())
        params_files.append(hardware_file)
    else:
        specs = lockstep(suite()) if args.lockstep else suite()
    context = rclpy.context.Context()
    executor = None
    nodes = []
    running = None
    recorder = None
    code = 0
    watch = SuiteWatch([s.name for s in plant_nodes()] + ['hardware_bridge'],
                       args.stall_timeout, 2 * args.stall_timeout)

    def supervise():
        signals.check()
        if running is None:
            return
        failed = apply_policy(running, watch, time.monotonic())
        if failed is not None:
            raise SuiteFailed(failed)
    signals = StopSignals()
    try:
        signal.signal(signal.SIGINT, signals)
        signal.signal(signal.SIGTERM, signals)
        if layout == 'single' and args.realtime is not None:
            _realtime_self(args.realtime)     # before ROS: its threads inherit the policy
        rclpy.init(args=['--ros-args', *(a for f in params_files for a in ('--params-file', f))],
                   context=context, signal_handler_options=SignalHandlerOptions.NO)
        discovery_started = time.monotonic()
        executor = make_executor(context)
        nodes.append(MonitorNode(context, namespace))
        executor.add_node(nodes[0])
        client = ArmClient(nodes[0], executor, namespace=namespace)
        if layout == 'single':
            for spec in specs:                # imports while discovery runs
                importlib.import_module(spec.module)
        else:                                 # processes import, held until the check passes
            running = ProcessSuite(process_groups(layout, specs), namespace, params_files,
                                   args.on_exit, args.max_restarts, args.stop_timeout,
                                   args.realtime, on_start=watch.started)
            running.start(hold=True)
        left = args.discovery_wait - (time.monotonic() - discovery_started)
        seen = running_suite_nodes(client, max(left, 0.0), specs)
        if seen:
            report(refusal(namespace, seen))
            return 1
        if args.record:
            from .recording import BagRecorder, suite_inputs
            report(f'recording into {args.record}')
            recorder = BagRecorder(nodes[0], args.record, on_subscribed=lambda topics, t: report(
                f'recording {", ".join(topics)} (from +{t:.1f} s)'),
                inputs=suite_inputs(namespace))
        client.on_spin = supervise
        signals.defer = True                  # callbacks run from here on
        if layout == 'single':
            running = InProcessSuite(build_in_process(context, namespace, specs))
            for node in running.nodes:
                executor.add_node(node)
            nodes += running.nodes
        else:
            hardware.release_in_order(running, client)
        DiagnosticsListener(nodes[0], watch, namespace)
        mode = {'single': 'one process', 'per-node': f'{len(specs)} processes'}.get(layout) \
            or 'processes ' + ' + '.join(running.groups)
        print(f'[vsa_arm_launch] {len(specs)} nodes in {namespace} ({mode}'
              f'{", lockstep" if args.lockstep else ""}{hardware_text(args, specs)}), '
              f'{DOMAIN_ID}={domain_id()}, params {" + ".join(params_files)}; q [rad], '
              f'K [N m/rad]; Ctrl-C stops', file=sys.stderr)
        dashboard = Dashboard(client, watch, demo=args.demo, quiet=args.quiet)
        end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            supervise()
            dashboard.tick()
    except SuiteFailed as failed:
        code = failed.args[0]
    except hardware.HardwareLaunchError as failed:
        report(f'{failed}; stopping the suite')
        code = 1
    except Stop as stop:
        report(f'{stop}: stopping')
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            with bounded_teardown():      # one process: the bridge quick-stops first
                release_hardware(nodes)
            if recorder is not None:
                recorder.close()
                report(recorder.summary([client.resolve_node(s.name) for s in specs]))
        finally:
            try:
                if running is not None:
                    running.stop()
            finally:
                with bounded_teardown(interrupt=True):    # Ctrl-C again ends a hung teardown
                    if executor is not None:
                        executor.shutdown()
                    for node in reversed(nodes):          # the nodes in reverse of their start
                        node.destroy_node()
                    rclpy.try_shutdown(context=context)
        if sys.stdout.isatty():
            print()
    return code


if __name__ == '__main__':
    sys.exit(main())
