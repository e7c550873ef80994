"""Who writes the loop's topics (rclpy glue around vsa_arm_control.authority.writer_problem).

    self.writers = WriterWatch(self, {'motor_command': None, 'joint_states': 'own'})

Every ``period`` seconds (and on ``check()``) the node asks the graph for the
publishers of each topic (``get_publishers_info_by_topic``) and warns, naming
the nodes, when a topic has a writer it does not expect: for 'own' topics any
writer but this node, for the others more writers than
authority.EXPECTED_WRITERS allows or a writer of another type. A problem is
logged when it appears or changes, and again every ``repeat`` seconds while
it lasts; ``problems`` holds the present ones ({topic: text}).
"""

import time

from .authority import writer_problem

GRAPH_CHECK_PERIOD_S = 2.0
REPEAT_S = 30.0


def _full_name(namespace, name):
    return f'{namespace.rstrip("/")}/{name}'


class WriterWatch:
    """Periodic graph check of the writers of ``topics`` ({relative topic: 'own' or None})."""

    def __init__(self, node, topics, period=GRAPH_CHECK_PERIOD_S, repeat=REPEAT_S):
        self.node = node
        self.topics = dict(topics)
        self.repeat = repeat
        self.problems = {}
        self._logged = {}                # topic -> (text, time logged)
        self._own = _full_name(node.get_namespace(), node.get_name())
        self.timer = node.create_timer(period, self.check)

    def check(self):
        """Look at the graph now; returns {topic: problem} of the present problems."""
        now = time.monotonic()
        for topic, role in self.topics.items():
            infos = self.node.get_publishers_info_by_topic(topic)
            writers = [(_full_name(i.node_namespace, i.node_name), i.topic_type) for i in infos]
            problem = writer_problem(topic, writers, self._own if role == 'own' else None)
            if problem is None:
                self.problems.pop(topic, None)
                self._logged.pop(topic, None)
                continue
            self.problems[topic] = problem
            text, at = self._logged.get(topic, (None, -self.repeat))
            if text != problem or now - at >= self.repeat:
                self._logged[topic] = (problem, now)
                self.node.get_logger().warning(problem)
        return dict(self.problems)
