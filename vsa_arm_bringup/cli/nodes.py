"""list nodes, like ros2 node list, once the graph has settled (>= 3 s)"""

from .base import GRAPH_TIMEOUT, client, settled_graph

EXAMPLES = ['vsa_arm nodes', 'vsa_arm nodes --all --timeout 20']
TIMEOUT = GRAPH_TIMEOUT


def add_arguments(p):
    p.add_argument('-a', '--all', action='store_true', help="also hidden nodes ('_' names)")


def main(args):
    with client(args) as arm:
        state, complete = settled_graph(arm, args.timeout)
    for name in state.nodes:
        if args.all or not name.rpartition('/')[2].startswith('_'):
            print(name)
    return 0 if complete else 1
