"""list topics with their types, like ros2 topic list -t, once the graph has settled"""

from .base import GRAPH_TIMEOUT, client, settled_graph

EXAMPLES = ['vsa_arm topics', 'vsa_arm topics --timeout 20']
TIMEOUT = GRAPH_TIMEOUT


def add_arguments(p):
    pass


def main(args):
    with client(args) as arm:
        state, complete = settled_graph(arm, args.timeout)
    for name, types in state.topics:
        print(f'{name} [{", ".join(types)}]')
    return 0 if complete else 1
