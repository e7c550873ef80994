"""one line per joint: q, dq, tau_E and K, and the decoupler's status"""

import math
import sys

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..messages import flow_yaml
from .base import client, seconds

EXAMPLES = ['vsa_arm status', 'vsa_arm status --watch --period 0.2']
STREAMS = {'joint_states': JointState, 'joint_stiffness': Float64MultiArray,
           'decoupler/status': Float64MultiArray}


def add_arguments(p):
    p.add_argument('--watch', action='store_true', help='refresh until Ctrl-C')
    p.add_argument('--period', type=seconds, default=0.5,
                   help='refresh period with --watch [s] (default: %(default)s)')


def report(arm, stale_after):
    """Lines for ``status`` from the newest messages, and what is missing."""
    latest = {name: arm.latest(name, cls) for name, cls in STREAMS.items()}
    missing = []
    for name in STREAMS:
        topic = arm.resolve(name)
        age = arm.age(name)
        if latest[name] is None:
            why = 'no message yet' if arm.node.count_publishers(topic) else 'no publisher'
            missing.append(f'{topic}: {why}')
        elif stale_after and age > stale_after:
            missing.append(f'{topic}: stale, last message {age:.1f} s ago')
    states, stiffness_msg = latest['joint_states'], latest['joint_stiffness']
    stiffness = list(stiffness_msg.data) if stiffness_msg else []
    names = list(states.name) if states else [f'joint[{i}]' for i in range(len(stiffness))]
    q = list(states.position) if states else []
    columns = [(q, '+9.4f'), ([math.degrees(v) for v in q], '+8.2f'),
               (list(states.velocity) if states else [], '+10.4f'),
               (list(states.effort) if states else [], '+11.4f'), (stiffness, '11.3f')]
    lines = []
    if names:
        lines.append(f'{"joint":<10} {"q [rad]":>9} {"q [deg]":>8} {"dq [rad/s]":>10} '
                     f'{"tau_E [N m]":>11} {"K [N m/rad]":>11}')
    for i, name in enumerate(names):
        cells = [format(values[i], fmt) if i < len(values) else '-' for values, fmt in columns]
        lines.append(f'{name:<10} ' + ' '.join(cells))
    status = latest['decoupler/status']
    if status is not None:
        labels = ', '.join(d.label for d in status.layout.dim if d.label)
        lines.append(f'decoupler/status: {flow_yaml(list(status.data))}'
                     + (f'  (dims: {labels})' if labels else ''))
    return lines, missing


def main(args):
    try:
        with client(args) as arm:
            for name, cls in STREAMS.items():
                arm.stream(name, cls)
            arm.spin_until(lambda: all(arm.latest(n, c) is not None for n, c in STREAMS.items()),
                           args.timeout)
            while True:
                lines, missing = report(arm, args.watch and 3 * args.period)
                if args.watch and sys.stdout.isatty():
                    print('\x1b[H\x1b[2J', end='')
                print('\n'.join(lines + [f'missing: {m}' for m in missing]), flush=True)
                if missing and not args.watch:
                    print(arm.hint(), file=sys.stderr)
                    return 1
                if not args.watch:
                    return 0
                arm.spin_for(args.period)
                if not sys.stdout.isatty():
                    print('---')
    except KeyboardInterrupt:
        return 0 if args.watch else 130
