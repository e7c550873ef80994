"""send a joint position setpoint q_d [rad] on joint_setpoint"""

from .base import client, joint_values

EXAMPLES = ['vsa_arm setpoint shoulder=0.5 elbow=0.2', 'vsa_arm setpoint elbow=-0.3']
UNIT = 'rad'


def add_arguments(p):
    p.add_argument('joints', nargs='*', metavar='JOINT=RAD')


def main(args):
    with client(args) as arm:
        sent = arm.send_setpoint(joint_values(args, UNIT))
    print('joint setpoint sent: ' + ', '.join(f'{n}={v:g} {UNIT}' for n, v in sent.items()))
    return 0
