"""get or change a lifecycle node's state (like ros2 lifecycle get/set), e.g. the hardware_bridge"""

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

from .base import ArmError, CliError, client

EXAMPLES = ['vsa_arm lifecycle hardware_bridge',
            'vsa_arm lifecycle hardware_bridge configure',
            'vsa_arm lifecycle hardware_bridge activate']
# transition label -> lifecycle_msgs/Transition id (the ros2 lifecycle set names)
TRANSITIONS = {'configure': Transition.TRANSITION_CONFIGURE,
               'cleanup': Transition.TRANSITION_CLEANUP,
               'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE,
               'shutdown': Transition.TRANSITION_INACTIVE_SHUTDOWN}


def add_arguments(p):
    p.add_argument('node', help='the lifecycle node (relative names in the namespace)')
    p.add_argument('transition', nargs='?', choices=sorted(TRANSITIONS),
                   help='the transition to trigger; none: print the state')


def state(arm, node):
    return arm.call(GetState, f'{node}/get_state', GetState.Request(), node=node).current_state


def not_lifecycle(arm, node):
    """True for a node that runs and offers services, none of them lifecycle ones."""
    if node not in arm.node_names():
        return False
    namespace, _, name = node.rpartition('/')
    try:
        services = {s for s, _ in arm.node.get_service_names_and_types_by_node(
            name, namespace or '/')}
    except Exception:  # noqa: BLE001 - the node left meanwhile (NodeNameNonExistentError)
        return False
    return bool(services) and f'{node}/get_state' not in services


def main(args):
    with client(args) as arm:
        node = arm.resolve_node(args.node)
        request = ChangeState.Request()
        try:
            if args.transition is None:
                print(state(arm, node).label)
                return 0
            request.transition.id = TRANSITIONS[args.transition]
            response = arm.call(ChangeState, f'{node}/change_state', request, node=node)
        except ArmError:
            if not_lifecycle(arm, node):       # judged once its services had time to show
                raise CliError(f'{node} is not a lifecycle node (no {node}/get_state '
                               'service)') from None
            raise
        now = state(arm, node).label
        if not response.success:
            raise CliError(f'{node}: transition {args.transition} refused or failed; '
                           f'state {now} (the node\'s log says why)')
        print(f'{node}: {args.transition} -> {now}')
    return 0
