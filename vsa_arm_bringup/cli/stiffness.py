"""set the joint stiffness K_d [N m/rad] (decoupler <joint>.stiffness)"""

from .base import client, parse_assignments
from .param import print_results

EXAMPLES = ['vsa_arm stiffness shoulder=6.0', 'vsa_arm stiffness shoulder=6.0 elbow=4.0']


def add_arguments(p):
    p.add_argument('joints', nargs='*', metavar='JOINT=N_M_PER_RAD')


def main(args):
    values = parse_assignments(args.joints, 'N m/rad')
    with client(args) as arm:
        results = arm.set_stiffness(values)
    return 0 if print_results([f'{j}.stiffness' for j in values], results) else 1
