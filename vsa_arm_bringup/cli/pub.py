"""publish one message, like ros2 topic pub --once"""

import yaml

from ..messages import fill_message
from .base import UsageError, client, count, message_type, topic_name

EXAMPLES = ["vsa_arm pub external_torque std_msgs/msg/Float64MultiArray '{data: [0.5, 0.0]}'",
            "vsa_arm pub joint_setpoint sensor_msgs/msg/JointState "
            "'{name: [shoulder], position: [0.3]}'"]


def add_arguments(p):
    p.add_argument('topic', help='topic name, relative to the namespace or absolute')
    p.add_argument('type', help='message type, e.g. std_msgs/msg/Float64MultiArray')
    p.add_argument('values', nargs='?', default='{}',
                   help="message fields as YAML (default: '{}')")
    p.add_argument('--wait-subscribers', type=count, default=1, metavar='N',
                   help='wait for N matched subscribers before publishing (default: 1)')


def main(args):
    topic = topic_name(args.topic, args.namespace)
    msg_class = message_type(args.type)
    try:
        values = yaml.safe_load(args.values) if args.values else {}
    except yaml.YAMLError as e:
        raise UsageError(f'VALUES is not valid YAML: {e}') from None
    try:
        msg = fill_message(msg_class(), values if values is not None else {})
    except ValueError as e:
        raise UsageError(str(e)) from None
    with client(args) as arm:
        acked, best_effort = arm.publish(topic, msg, args.wait_subscribers)
    note = f'; {best_effort} best-effort subscriber(s) cannot confirm delivery' \
        if best_effort else ''
    print(f'published 1 message on {topic} (acknowledged by {acked} subscriber(s){note})')
    return 0
