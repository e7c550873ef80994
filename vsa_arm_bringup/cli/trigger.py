"""call a std_srvs/Trigger service, e.g. hardware_bridge/halt or hardware_bridge/recover"""

from .base import client

EXAMPLES = ['vsa_arm trigger hardware_bridge/halt', 'vsa_arm trigger hardware_bridge/recover',
            'vsa_arm trigger joint_sim/reset', 'vsa_arm trigger decoupler/rearm']


def add_arguments(p):
    p.add_argument('service', help='service name (relative names in the namespace)')


def main(args):
    with client(args) as arm:
        success, message = arm.call_trigger(args.service)
    print(message)
    return 0 if success else 1
