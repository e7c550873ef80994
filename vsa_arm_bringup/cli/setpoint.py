"""send a joint position setpoint q_d [rad] on joint_setpoint"""

from .base import client, parse_assignments

EXAMPLES = ['vsa_arm setpoint shoulder=0.5 elbow=0.2', 'vsa_arm setpoint elbow=-0.3']


def add_arguments(p):
    p.add_argument('joints', nargs='*', metavar='JOINT=RAD')


def main(args):
    values = parse_assignments(args.joints, 'rad')
    with client(args) as arm:
        arm.send_setpoint(values)
    print('joint setpoint sent: ' + ', '.join(f'{n}={v:g} rad' for n, v in values.items()))
    return 0
