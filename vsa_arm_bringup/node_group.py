"""``python -m vsa_arm_bringup.node_group``: one process of the launched suite.

    python -m vsa_arm_bringup.node_group [--hold] \\
        --node decoupler=vsa_arm_control.decoupler_node:DecouplerNode \\
        --node shoulder_m1_pid=vsa_arm_control.motor_pid_node:MotorPidNode ... \\
        --ros-args -r __ns:=/vsa_arm --params-file config/vsa_arm.yaml --params-file more.yaml

Every ``--node NAME=MODULE:CLASS`` on one executor, through
ros_common.spin_nodes as each console script runs its node (bounded
spin_once loop, SIGINT/SIGTERM shut down cleanly). Parameters come from the
params files (a section per node, e.g. a PID's ``motor``); the namespace
from the ``__ns`` remap. The launcher builds this command
(vsa_arm_bringup.suite.group_command).

``--hold``: import the node modules, then wait for one line on stdin before
ROS starts. The launcher looks for a suite already running meanwhile, so the
imports (most of a node's start-up) overlap that wait; it sends the line to
start, or closes stdin (this process then exits 0 without starting ROS).
"""

import argparse
import importlib
import sys

from vsa_arm_control.ros_common import spin_nodes

from .environment import default_discovery_range


def node_classes(entries):
    """[(name, Node subclass)] from 'NAME=MODULE:CLASS' entries (imports the modules)."""
    out = []
    for entry in entries:
        name, _, where = entry.partition('=')
        module, _, cls = where.partition(':')
        if not (name and module and cls):
            raise SystemExit(f'--node {entry!r}: expected NAME=MODULE:CLASS')
        out.append((name, getattr(importlib.import_module(module), cls)))
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    parser = argparse.ArgumentParser(prog='python -m vsa_arm_bringup.node_group',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--node', action='append', required=True, metavar='NAME=MODULE:CLASS')
    parser.add_argument('--hold', action='store_true',
                        help='wait for a line on stdin before starting ROS')
    args = parser.parse_args(argv[:split])
    classes = node_classes(args.node)
    try:
        if args.hold and not sys.stdin.readline():
            return 0                              # the launcher called it off
    except KeyboardInterrupt:
        return 0
    try:
        default_discovery_range()   # as the launcher's, when started alone
    except ValueError as bad:
        print(f'node_group: {bad}', file=sys.stderr)
        return 2
    spin_nodes([lambda context, n=name, c=cls: c(node_name=n, context=context)
                for name, cls in classes], args=argv[split:] or None)
    return 0


if __name__ == '__main__':
    sys.exit(main())
