"""print messages of a topic like ros2 topic echo"""

import math
import sys

from ..messages import to_yaml
from .base import CliError, UsageError, client, count, message_type, topic_name

EXAMPLES = ['vsa_arm echo joint_states --once',
            'vsa_arm echo joint_stiffness --count 5',
            'vsa_arm echo /vsa_arm/joint_states --field position',
            'vsa_arm echo motor_command --type sensor_msgs/msg/JointState']
TIMEOUT = None           # wait for messages until Ctrl-C unless -t is given
TYPE_QUIET = 2.0         # s, discovery often takes ~1-3 s; then say that we wait


def add_arguments(p):
    p.add_argument('topic', help='topic name, relative to the namespace or absolute')
    p.add_argument('message_type', nargs='?', help='message type (same as --type)')
    p.add_argument('--type', help='message type, e.g. sensor_msgs/msg/JointState '
                                  '(default: discovered from the graph)')
    p.add_argument('--once', action='store_true', help='print one message and exit')
    p.add_argument('--count', type=count, metavar='N', help='print N messages and exit')
    p.add_argument('--field', help="print only this field, e.g. 'position' or 'header.stamp'")
    p.add_argument('--truncate-length', '-l', type=count, default=128, metavar='N',
                   help='truncate arrays and strings to this length (default: %(default)s)')
    p.add_argument('--full-length', '-f', action='store_true', help='never truncate')


def check_field(msg_class, field):
    probe = msg_class()
    for name in field:
        if not hasattr(probe, 'get_fields_and_field_types') or \
                name not in probe.get_fields_and_field_types():
            raise UsageError(f'invalid --field {".".join(field)!r} for {msg_class.__name__}')
        probe = getattr(probe, name)


def main(args):
    topic = topic_name(args.topic, args.namespace)
    type_name = args.type or args.message_type
    msg_class = message_type(type_name) if type_name else None
    wanted = 1 if args.once else args.count
    truncate = None if args.full_length else args.truncate_length
    field = [f for f in (args.field or '').split('.') if f]
    timeout = math.inf if args.timeout is None else args.timeout

    def show(msg):
        for name in field:
            msg = getattr(msg, name)
        print(to_yaml(msg, truncate), end='---\n', flush=True)

    try:
        with client(args) as arm:
            if msg_class is None:
                msg_class = arm.topic_type(topic, min(TYPE_QUIET, timeout))
                if msg_class is None:
                    print(f'waiting for topic {topic} to appear (Ctrl-C to stop)...',
                          file=sys.stderr, flush=True)
                    msg_class = arm.topic_type(topic, max(timeout - TYPE_QUIET, 0.0))
                if msg_class is None:
                    raise CliError(f'topic {topic} not found within {args.timeout} s; '
                                   f'{arm.hint()}')
            check_field(msg_class, field)
            received = arm.echo(topic, wanted, msg_class, timeout, show)
    except KeyboardInterrupt:
        return 0
    if wanted is not None and len(received) < wanted:
        raise CliError(f'{len(received)} of {wanted} message(s) on {topic} '
                       f'within {args.timeout} s')
    return 0
