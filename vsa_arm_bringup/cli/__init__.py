"""``vsa_arm``: the user command line for the vsa_arm suite (no ``ros2`` needed).

    vsa_arm setpoint shoulder=0.5 elbow=0.2     # q_d [rad] on joint_setpoint
    vsa_arm stiffness shoulder=6.0              # decoupler shoulder.stiffness [N m/rad]
    vsa_arm status --watch                      # q, K per joint
    vsa_arm echo joint_states --once            # like ros2 topic echo
    vsa_arm pub external_torque std_msgs/msg/Float64MultiArray '{data: [0.5, 0.0]}'
    vsa_arm param get|set|list decoupler ...    # like ros2 param
    vsa_arm topics / vsa_arm nodes              # like ros2 topic list -t / ros2 node list
    vsa_arm scenario impact_load -o results     # rerun a paper experiment (figs. 6-14)
    vsa_arm bag record|info|plot DIR ...        # rosbag2 recordings (rosbags)

For pip installs, which have no ``ros2`` CLI; on a ROS machine ``ros2`` works too.
One module per verb (ros2cli's verb/ layout), each a thin layer over
vsa_arm_bringup.client.ArmClient. Relative topic and node names resolve in
``--namespace`` (default /vsa_arm).

Network: ROS_DOMAIN_ID is honoured as by any ROS node. Discovery is
localhost-only like the rest of the suite: an unset or empty
ROS_AUTOMATIC_DISCOVERY_RANGE becomes LOCALHOST unless the legacy
ROS_LOCALHOST_ONLY is set (export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to reach
a suite on another machine).

``nodes`` and ``topics`` print the graph once it has settled (see
vsa_arm_bringup.graph: at least 3 s without change); if it is still changing
at ``--timeout`` they print what they have, warn on stderr and exit 1.

Exit codes: 0 ok; 1 refused by a node, not found, timed out or incomplete;
2 usage error; 130 Ctrl-C during a one-shot command (``echo`` and
``status --watch`` are stopped with Ctrl-C and exit 0).
"""

import argparse
import os
import sys

from . import bag, echo, lifecycle, nodes, param, pub, scenario, setpoint, status, stiffness, \
    topics, trigger
from .base import TIMEOUT, ArmError, CliError, seconds

VERBS = (echo, pub, setpoint, stiffness, param, status, topics, nodes, lifecycle, trigger,
         scenario, bag)


def _help(module):
    return module.__doc__.strip().splitlines()[0]


def _add_verb(sub, name, help, examples, add_arguments, func, timeout):
    p = sub.add_parser(name, help=help, description=help,
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog='examples:\n' + '\n'.join('  ' + e for e in examples))
    p.set_defaults(func=func, parser=p)
    p.add_argument('-n', '--namespace', default='/vsa_arm',
                   help='namespace of relative topic and node names (default: %(default)s)')
    p.add_argument('-t', '--timeout', type=seconds, default=timeout,
                   help='seconds to wait for discovery, services and acknowledgements'
                        + (f' (default: {timeout})' if timeout else
                           '; and for the messages (default: wait until Ctrl-C)'))
    add_arguments(p)
    return p


def build_parser():
    parser = argparse.ArgumentParser(
        prog='vsa_arm', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Command the vsa_arm suite and look at it, without the ros2 CLI.',
        epilog='examples:\n'
               '  vsa_arm setpoint shoulder=0.5 elbow=0.2\n'
               '  vsa_arm stiffness shoulder=6.0\n'
               '  vsa_arm status --watch\n'
               '  vsa_arm echo joint_states --once\n'
               '  vsa_arm pub external_torque std_msgs/msg/Float64MultiArray '
               "'{data: [0.5, 0.0]}'\n"
               '  vsa_arm param set decoupler gravity_compensation false\n\n'
               'ROS_DOMAIN_ID is honoured; discovery is localhost-only unless\n'
               'ROS_AUTOMATIC_DISCOVERY_RANGE is set to a value. Exit codes: 0 ok,\n'
               '1 refused/timeout/incomplete, 2 usage, 130 interrupted.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for verb in VERBS:
        name = verb.__name__.rpartition('.')[2]
        if hasattr(verb, 'ACTIONS'):       # param get|set|list
            group = sub.add_parser(name, help=_help(verb), description=_help(verb))
            group.set_defaults(parser=group)
            actions = group.add_subparsers(dest=f'{name}_command', metavar='ACTION')
            for a in verb.ACTIONS:
                _add_verb(actions, a.name, a.help, a.examples, a.add_arguments, a.main,
                          TIMEOUT)
        else:
            _add_verb(sub, name, _help(verb), verb.EXAMPLES, verb.add_arguments, verb.main,
                      getattr(verb, 'TIMEOUT', TIMEOUT))
    return parser


def main(argv=None):
    """Entry point of the ``vsa_arm`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage error (2)
        return e.code if isinstance(e.code, int) else 2
    if not hasattr(args, 'func'):
        getattr(args, 'parser', parser).print_help(sys.stderr)
        return 2
    try:
        return args.func(args)
    except CliError as e:
        if e.code == 2:
            args.parser.print_usage(sys.stderr)
        print(f'{args.parser.prog}: error: {e}', file=sys.stderr)
        return e.code
    except ArmError as e:
        print(f'{args.parser.prog}: error: {e}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `vsa_arm echo joint_states | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
