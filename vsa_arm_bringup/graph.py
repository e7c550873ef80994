"""When is a discovered ROS graph complete? (no rclpy import; give it a node)

DDS has no "discovery done" marker. A new participant learns the others
through their announcements and heartbeats: many answer within tens of ms,
but what the first exchange missed comes with the next periodic resend, and
Fast DDS resends every 3 s by default (participant announcements and the
writers' heartbeats, which carry the node names on ``ros_discovery_info``).
Against the suite the last node often arrives seconds after the first, with
quiet gaps of seconds in between, on an idle machine as on a loaded one.

So a graph counts as settled when
- it is consistent: every discovered endpoint's node name is known (the
  names arrive separately from the endpoints) and every known node has at
  least one publisher discovered (every rclpy/rclcpp node publishes
  /parameter_events);
- and it has not changed for ``max(floor, ratio * time to its last change)``:
  at least one resend period, longer when discovery itself was slow (a
  loaded machine stretches every step).
"""

from dataclasses import dataclass

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'   # rmw's node name before the discovery info arrives
QUIET_FLOOR = 3.0   # s, Fast DDS's default announcement and heartbeat period
QUIET_RATIO = 1.0   # quiet needed per second that discovery took until its last change


class GraphSettle:
    """Decides, from successive snapshots, when the graph has stopped changing.

    Pure: ``update`` takes the time, so the rule is testable without ROS.
    """

    def __init__(self, start, floor=QUIET_FLOOR, ratio=QUIET_RATIO):
        self.start = start          # s, when discovery began (before the context started)
        self.floor = floor
        self.ratio = ratio
        self.snapshot = None
        self.changed = start        # s, time of the last change seen

    def quiet_needed(self) -> float:
        """Seconds without change that make the current snapshot final."""
        return max(self.floor, self.ratio * (self.changed - self.start))

    def update(self, now, snapshot, consistent=True) -> bool:
        """Record ``snapshot`` (any comparable value) at ``now``; True once settled."""
        if snapshot != self.snapshot:
            self.snapshot, self.changed = snapshot, now
        return consistent and now - self.changed >= self.quiet_needed()


@dataclass(frozen=True)
class GraphState:
    """What one node sees of the graph at one moment (itself left out)."""

    nodes: tuple        # fully qualified node names, sorted (duplicates kept)
    topics: tuple       # ((name, (type, ...)), ...) sorted
    endpoints: int      # publishers + subscriptions on those topics
    unnamed: int        # endpoints whose node name is not known yet
    silent: tuple       # known nodes with no publisher discovered yet

    @property
    def consistent(self) -> bool:
        return not self.unnamed and not self.silent

    def key(self):
        """The part whose change means discovery is still going on."""
        return self.nodes, self.topics, self.endpoints, self.unnamed, self.silent


def other_node_names(node):
    """Fully qualified names of the nodes in the graph except ``node`` itself
    (another node with the same name is kept: it is a duplicate)."""
    names = list(node.get_fully_qualified_node_names())
    own = node.get_fully_qualified_name()
    if own in names:
        names.remove(own)
    return sorted(names)


def graph_state(node) -> GraphState:
    """A GraphState of what ``node`` has discovered."""
    nodes = other_node_names(node)
    topics = tuple(sorted((name, tuple(types))
                          for name, types in node.get_topic_names_and_types()))
    endpoints = unnamed = 0
    for name, _ in topics:
        for info in (*node.get_publishers_info_by_topic(name),
                     *node.get_subscriptions_info_by_topic(name)):
            endpoints += 1
            unnamed += info.node_name == UNKNOWN_NODE
    silent = tuple(n for n in nodes if not _publishes(node, n))
    return GraphState(tuple(nodes), topics, endpoints, unnamed, silent)


def _publishes(node, fqn) -> bool:
    namespace, _, name = fqn.rpartition('/')
    try:
        return bool(node.get_publisher_names_and_types_by_node(name, namespace or '/'))
    except Exception:  # noqa: BLE001 - NodeNameNonExistentError: it left meanwhile
        return True     # gone: the next snapshot differs anyway
