"""set the joint stiffness K_d [N m/rad] (decoupler <joint>.stiffness)"""

from .base import client, joint_values
from .param import print_results

EXAMPLES = ['vsa_arm stiffness shoulder=6.0', 'vsa_arm stiffness shoulder=6.0 elbow=4.0']


def add_arguments(p):
    p.add_argument('joints', nargs='*', metavar='JOINT=N_M_PER_RAD')


def main(args):
    stiffness = joint_values(args, 'N m/rad')
    with client(args) as arm:
        ok = print_results([f'{j}.stiffness' for j in stiffness], arm.set_stiffness(stiffness))
    return 0 if ok else 1
