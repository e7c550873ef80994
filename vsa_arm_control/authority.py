"""Command authority (pure): which motor commands a plant accepts, and who may write a topic.

What stops a local process from commanding the motors (docs/faults.md):

* ``CommandAuthority``: the plant (joint_sim, the hardware bridge in effort
  mode) accepts a motor's command only if its stamp is the stamp of one of
  the last ``window`` motor states the plant itself published: a PID stamps
  each motor_command with the state it answers (motor_control), so a writer
  that does not follow the plant's states (an unstamped ``ros2 topic pub``, a
  replay, a second suite) is refused and counted per motor.
* ``writer_problem``: judged on the ROS graph (``get_publishers_info_by_topic``,
  vsa_arm_control.graph_watch): a state topic has exactly one writer, the
  plant; motor_setpoint one, the decoupler; motor_command one per motor; a
  writer of another type is named too. rclpy's MessageInfo carries no
  publisher GID in this Jazzy, so a message cannot be filtered by its writer:
  the check warns, naming the node.

Neither stops a process on the same domain that reads motor_states and
answers them; SROS2 (access control per topic) is the real answer on a ROS
distribution whose Fast DDS has its security plugins.
"""

from collections import deque

from .model import MOTORS

COMMAND_STAMP_WINDOW = 256      # states (a default; joint_sim: motor_command_timeout x step_rate)
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
# topic -> (most writers expected, their type)
EXPECTED_WRITERS = {
    'motor_command': (len(MOTORS), JOINT_STATE_TYPE),
    'motor_setpoint': (1, JOINT_STATE_TYPE),
    'motor_states': (1, JOINT_STATE_TYPE),
    'joint_states': (1, JOINT_STATE_TYPE),
}


class CommandAuthority:
    """The stamps of the plant's last ``window`` motor states (each with its index in
    the order published) and the commands refused per motor. ``window`` may change."""

    def __init__(self, motors=MOTORS, window=COMMAND_STAMP_WINDOW):
        if window < 1:
            raise ValueError(f'window: must be >= 1 state, got {window}')
        self.window = int(window)
        self.refused = {m: 0 for m in motors}    # commands refused per motor
        self.state_index = -1                    # of the newest state published
        self._index = {}                         # stamp [ns] -> state index
        self._order = deque()

    def published(self, stamp_ns: int):
        """The plant published a motor state stamped ``stamp_ns`` [ns] (repeats are one)."""
        if stamp_ns in self._index:
            return
        self.state_index += 1
        self._index[stamp_ns] = self.state_index
        self._order.append(stamp_ns)
        while len(self._order) > self.window:
            self._index.pop(self._order.popleft(), None)

    def answers(self, stamp_ns: int) -> bool:
        """True when ``stamp_ns`` is the stamp of one of the recent states."""
        return stamp_ns in self._index

    def index_of(self, stamp_ns: int):
        """The index of the recent state stamped ``stamp_ns``, or None."""
        return self._index.get(stamp_ns)

    def judge(self, motors, stamp_ns: int) -> str:
        """None to accept a command for ``motors`` stamped ``stamp_ns``; else the reason
        (naming the motors), and the refusal is counted for each of them."""
        if stamp_ns in self._index:
            return None
        for m in motors:
            self.refused[m] = self.refused.get(m, 0) + 1
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return (f'motor_command for {", ".join(motors)} refused: its stamp {sec}.{nsec:09d} '
                f'answers none of the last {self.window} motor_states of this plant (a '
                'motor_pid stamps each command with the state it answers; an older one is '
                'stale)')

    def clear(self):
        """Forget the states (a reset plant: commands answering old states are refused)."""
        self._index.clear()
        self._order.clear()


def writer_problem(topic, writers, own=None, expected=None):
    """Why the writers of ``topic`` are not what the suite expects, or None.

    ``writers``: [(node full name, type name)] from the graph; ``own``: this
    node's full name when it is the topic's one legitimate writer (then any
    other writer is named); ``expected``: (most writers, type), by default
    EXPECTED_WRITERS[topic].
    """
    most, kind = expected or EXPECTED_WRITERS[topic]
    wrong = sorted({n for n, t in writers if t != kind})
    problems = []
    if wrong:
        problems.append(f'writer(s) of another type than {kind}: {", ".join(wrong)}')
    names = [n for n, t in writers if t == kind]
    if own is not None:
        others = sorted(n for n in names if n != own)
        if others:
            problems.append(f'unexpected writer(s) besides this node: {", ".join(others)}')
    elif len(names) > most:
        problems.append(f'{len(names)} writers, expected at most {most}: '
                        f'{", ".join(sorted(names))}')
    if not problems:
        return None
    if own is None and len(names) > most and len(set(names)) < len(names):   # a name twice
        problems.append('a node name seen twice is a restarted process\'s old endpoints '
                        'until discovery drops them, or a second suite')
    return f'{topic}: ' + '; '.join(problems) + (
        ' (this node cannot tell their messages apart: check what runs on this domain)')
