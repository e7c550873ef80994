"""The ``vsa_arm`` user CLI (vsa_arm_bringup.cli), against stand-in nodes.

Pins:
- ``setpoint`` delivers exactly one sensor_msgs/JointState (name, position) on
  /vsa_arm/joint_setpoint to a default-QoS subscriber before it exits, checks
  names against the decoupler's ``joints`` and values against its joint limits
  (refused with 1, nothing sent), and fails with 1 without a subscriber;
- ``stiffness`` sets ``<joint>.stiffness`` on /vsa_arm/decoupler through
  SetParameters, prints "Set parameter successful", or the node's refusal reason
  with exit code 1;
- ``param get/set/list`` round trip (VALUE parsed as YAML like ros2 param set);
- ``echo --once/--count`` print in ``ros2 topic echo`` format (YAML, fields in
  message order, ``---`` after each message), with the type found in the graph;
- ``pub`` fills and delivers std_msgs/Float64MultiArray and sensor_msgs/JointState;
- ``status`` shows q and K per joint, and says what is missing when nothing runs;
- ``nodes``/``topics`` list the graph once it has settled, and when it cannot
  settle within ``--timeout`` print what they have, warn on stderr and exit 1;
  exit codes 0 / 1 / 2; Ctrl-C exits 0 without a traceback; the console script
  honours ROS_DOMAIN_ID.

The CLI runs in-process (``cli.main(argv)`` in a thread, ROS_DOMAIN_ID set to the
harness' domain) while the test thread spins the stand-ins, or as a subprocess.
No assertion depends on timing: every wait is for a condition, with a generous
timeout that only bounds a failure.
"""

import os
import select
import signal
import subprocess
import sys
import threading
import time

import pytest
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from vsa_arm_bringup import cli, messages
from vsa_arm_control.ros_common import float_array, joint_state, latest_value_qos

WAIT = 30.0  # s, bound on any single wait; only reached when a test fails


class StandInDecoupler(Node):
    """/vsa_arm/decoupler as far as the CLI sees it: joints, stiffness, joint_setpoint."""

    MAX_K = 10.0

    def __init__(self, context):
        super().__init__('decoupler', namespace='/vsa_arm', context=context)
        self.declare_parameter('joints', ['shoulder', 'elbow'],
                               ParameterDescriptor(read_only=True))
        self.declare_parameter('shoulder.stiffness', 5.0)
        self.declare_parameter('elbow.stiffness', 5.0)
        self.declare_parameter('gravity_compensation', True)
        for name, value in (('model.limits.lower', [-2.0, -2.0]),
                            ('model.limits.upper', [2.0, 2.0])):
            self.declare_parameter(name, value, ParameterDescriptor(read_only=True))
        self.add_on_set_parameters_callback(self._on_set)
        self.setpoints = []
        self.create_subscription(JointState, 'joint_setpoint', self.setpoints.append, 10)

    def _on_set(self, parameters):
        for p in parameters:
            if p.name.endswith('.stiffness') and p.value > self.MAX_K:
                return SetParametersResult(
                    successful=False,
                    reason=f'{p.name}: {p.value} N m/rad is above the maximum '
                           f'{self.MAX_K} N m/rad')
        return SetParametersResult(successful=True)


class StandInSim(Node):
    """Publishes joint_states and joint_stiffness at 50 Hz, like joint_sim."""

    def __init__(self, context):
        super().__init__('joint_sim', namespace='/vsa_arm', context=context)
        states = self.create_publisher(JointState, 'joint_states', 10)
        stiffness = self.create_publisher(Float64MultiArray, 'joint_stiffness', 10)

        def tick():
            states.publish(joint_state(['shoulder', 'elbow'], [0.5, -0.25], [0.0, 0.1],
                                       [0.75, 0.1]))
            stiffness.publish(float_array([6.0, 4.0], 'joints'))
        self.create_timer(0.02, tick)


@pytest.fixture
def run(ros, capsys, monkeypatch):
    """run(*argv, during=None) -> (exit code, stdout, stderr) of cli.main in a thread.

    The test thread spins the harness meanwhile, calling ``during()`` each step.
    """
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros.domain_id))

    def _run(*argv, during=None):
        capsys.readouterr()
        box = {}

        def target():
            try:
                box['rc'] = cli.main(list(argv))
            except BaseException as e:  # noqa: BLE001 - re-raised in the test thread
                box['error'] = e
        thread = threading.Thread(target=target, daemon=True)
        thread.start()

        def finished():
            if during is not None:
                during()
            return not thread.is_alive()
        ros.spin_until(finished, WAIT)
        assert not thread.is_alive(), f'vsa_arm {" ".join(argv)} did not finish'
        if 'error' in box:
            raise box['error']
        out = capsys.readouterr()
        return box['rc'], out.out, out.err
    return _run


# --- local validation, help, exit code 2 (no ROS graph needed) -------------------

@pytest.mark.parametrize('argv', [
    ['setpoint', 'shoulder'],
    ['setpoint', 'shoulder=abc'],
    ['setpoint', 'shoulder=nan'],
    ['setpoint', 'shoulder=inf'],
    ['setpoint', 'shoulder=0.1', 'shoulder=0.2'],
    ['setpoint'],
    ['stiffness', '=6.0'],
    ['stiffness'],
    ['echo', 'joint_states', '--type', 'nonsense'],
    ['echo', 'bad topic name'],
    ['pub', 'external_torque', 'std_msgs/msg/NoSuchMessage', '{}'],
    ['pub', 'external_torque', 'std_msgs/msg/Float64MultiArray', '{nodata: [1]}'],
    ['pub', 'external_torque', 'std_msgs/msg/Float64MultiArray', '{data: [1, 2'],
    ['pub', 'external_torque', 'std_msgs/msg/Float64MultiArray', '{data: [a, b]}'],
    ['param', 'get', 'bad node', 'x'],
    ['param'],
    ['frobnicate'],
    [],
])
def test_usage_errors_exit_2(argv, capsys):
    assert cli.main(argv) == 2
    assert 'Traceback' not in capsys.readouterr().err


def test_help_exits_0(capsys):
    assert cli.main(['--help']) == 0
    assert 'vsa_arm setpoint shoulder=0.5 elbow=0.2' in capsys.readouterr().out
    for command in ('echo', 'pub', 'setpoint', 'stiffness', 'status', 'topics', 'nodes'):
        assert cli.main([command, '--help']) == 0
        assert 'examples:' in capsys.readouterr().out


def test_setpoint_error_names_the_problem(capsys):
    assert cli.main(['setpoint', 'shoulder=nan']) == 2
    err = capsys.readouterr().err
    assert 'shoulder' in err and 'finite' in err


# --- message <-> YAML, the ros2 topic echo format ---------------------------------

JOINT_STATE_YAML = """\
header:
  stamp:
    sec: 12
    nanosec: 500
  frame_id: base
name:
- shoulder
- elbow
position:
- 0.5
- -0.25
velocity: []
effort: []
"""


def sample_joint_state():
    msg = JointState(name=['shoulder', 'elbow'], position=[0.5, -0.25])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500
    msg.header.frame_id = 'base'
    return msg


def test_yaml_is_the_ros2_echo_format():
    assert messages.message_to_yaml(sample_joint_state()) == JOINT_STATE_YAML
    msg = float_array([0.5, 0.0], 'joints')
    assert messages.message_to_yaml(msg) == (
        'layout:\n  dim:\n  - label: joints\n    size: 2\n    stride: 2\n'
        '  data_offset: 0\ndata:\n- 0.5\n- 0.0\n')


def test_yaml_truncates_like_ros2_echo():
    text = messages.message_to_yaml(Float64MultiArray(data=[1.0] * 5), truncate_length=3)
    assert text.endswith('data:\n- 1.0\n- 1.0\n- 1.0\n- \'...\'\n')


def test_yaml_matches_rosidl_runtime_py_when_installed():
    convert = pytest.importorskip('rosidl_runtime_py')
    for msg in (sample_joint_state(), float_array([0.5, float('nan')], 'joints')):
        assert messages.message_to_yaml(msg) == convert.message_to_yaml(msg)
        assert messages.message_to_yaml(msg, 1) == \
            convert.message_to_yaml(msg, truncate_length=1)


def test_fill_message_nested_and_coerced():
    msg = messages.fill_message(Float64MultiArray(), {
        'layout': {'dim': [{'label': 'joints', 'size': 2, 'stride': 2}]}, 'data': [1, 0.5]})
    assert list(msg.data) == [1.0, 0.5]
    assert msg.layout.dim[0].label == 'joints' and msg.layout.dim[0].size == 2
    assert isinstance(msg.layout.dim[0], MultiArrayDimension)
    with pytest.raises(ValueError):
        messages.fill_message(JointState(), {'header': {'stamp': {'sec': 'soon'}}})


# --- setpoint ---------------------------------------------------------------------

def test_setpoint_delivers_one_joint_state(ros, run):
    decoupler = ros.add(StandInDecoupler)
    rc, out, err = run('setpoint', 'shoulder=0.5', 'elbow=0.2')
    assert rc == 0, err
    assert 'shoulder=0.5 rad' in out
    # Acknowledged before the CLI exited: it is in the reader's cache; take it.
    assert ros.spin_until(lambda: decoupler.setpoints, WAIT)
    assert len(decoupler.setpoints) == 1
    msg = decoupler.setpoints[0]
    assert list(msg.name) == ['shoulder', 'elbow']
    assert list(msg.position) == [0.5, 0.2]
    assert list(msg.velocity) == [] and list(msg.effort) == []


def test_setpoint_rejects_joints_the_decoupler_does_not_have(ros, run):
    decoupler = ros.add(StandInDecoupler)
    rc, _, err = run('setpoint', 'wrist=0.1')
    assert rc == 1
    assert 'wrist' in err and 'shoulder, elbow' in err
    ros.spin_for(0.2)
    assert decoupler.setpoints == []


def test_setpoint_beyond_the_joint_limits_is_refused_and_not_sent(ros, run):
    decoupler = ros.add(StandInDecoupler)
    rc, out, err = run('setpoint', 'shoulder=2.5')
    assert rc == 1 and out == ''
    assert 'shoulder 2.5 rad outside the joint limits [-2, 2] rad' in err
    ros.spin_for(0.2)
    assert decoupler.setpoints == []


def test_setpoint_without_subscriber_fails_clearly(run):
    rc, _, err = run('setpoint', 'shoulder=0.5', '--timeout', '1')
    assert rc == 1
    assert 'no subscriber on /vsa_arm/joint_setpoint' in err
    assert 'ROS_DOMAIN_ID' in err


# --- stiffness and param ----------------------------------------------------------

def test_stiffness_set_and_refused(ros, run):
    decoupler = ros.add(StandInDecoupler)
    rc, out, err = run('stiffness', 'shoulder=6.0')
    assert rc == 0, err
    assert out.strip() == 'Set parameter successful'
    assert decoupler.get_parameter('shoulder.stiffness').value == 6.0

    rc, out, err = run('stiffness', 'shoulder=12')
    assert rc == 1
    assert 'Set parameter failed: shoulder.stiffness: 12.0 N m/rad is above the maximum' in err
    assert decoupler.get_parameter('shoulder.stiffness').value == 6.0

    rc, out, err = run('stiffness', 'shoulder=7.0', 'elbow=3.5')
    assert rc == 0, err
    assert 'shoulder.stiffness: Set parameter successful' in out
    assert decoupler.get_parameter('elbow.stiffness').value == 3.5

    rc, _, err = run('stiffness', 'knee=3.0')
    assert rc == 1 and 'knee' in err


def test_stiffness_without_decoupler_fails_clearly(run):
    rc, _, err = run('stiffness', 'shoulder=6.0', '--timeout', '1')
    assert rc == 1
    assert 'node /vsa_arm/decoupler not reachable' in err


def test_param_get_set_list_round_trip(ros, run):
    decoupler = ros.add(StandInDecoupler)
    assert run('param', 'set', 'decoupler', 'shoulder.stiffness', '7.5')[:2] == \
        (0, 'Set parameter successful\n')
    assert run('param', 'get', 'decoupler', 'shoulder.stiffness')[:2] == \
        (0, 'Double value is: 7.5\n')
    assert run('param', 'get', '/vsa_arm/decoupler', 'shoulder.stiffness',
               '--hide-type')[:2] == (0, '7.5\n')
    assert run('param', 'set', 'decoupler', 'gravity_compensation', 'false')[0] == 0
    assert decoupler.get_parameter('gravity_compensation').value is False
    assert run('param', 'get', 'decoupler', 'joints')[:2] == \
        (0, "String values are: ['shoulder', 'elbow']\n")

    rc, out, _ = run('param', 'list', 'decoupler')
    assert rc == 0
    assert {'  joints', '  shoulder.stiffness', '  gravity_compensation'} <= \
        set(out.splitlines())
    rc, out, _ = run('param', 'list', 'decoupler', '--values')
    assert '  joints: [shoulder, elbow]' in out.splitlines()
    assert '  shoulder.stiffness: 7.5' in out.splitlines()


def test_param_refusals_exit_1(ros, run):
    ros.add(StandInDecoupler)
    rc, _, err = run('param', 'get', 'decoupler', 'no_such_parameter')
    assert rc == 1 and 'Parameter not set' in err
    rc, _, err = run('param', 'set', 'decoupler', 'shoulder.stiffness', '6')
    assert rc == 1
    assert 'Set parameter failed' in err and 'write 6.0' in err
    rc, _, err = run('param', 'set', 'decoupler', 'joints', '[a]')
    assert rc == 1 and 'Set parameter failed' in err


# --- echo and pub -----------------------------------------------------------------

def test_echo_once_prints_ros2_format(ros, run):
    probe = ros.probe()
    pub = probe.publisher('joint_states', JointState)
    msg = sample_joint_state()
    rc, out, err = run('echo', 'joint_states', '--once',
                       during=lambda: pub.get_subscription_count() and pub.publish(msg))
    assert rc == 0, err
    assert out == JOINT_STATE_YAML + '---\n'


def test_echo_count_field_and_type(ros, run):
    probe = ros.probe()
    pub = probe.publisher('/elsewhere/stiffness', Float64MultiArray)
    msg = float_array([6.0, 4.0])
    rc, out, err = run('echo', '/elsewhere/stiffness', '--count', '2', '--field', 'data',
                       '--type', 'std_msgs/msg/Float64MultiArray',
                       during=lambda: pub.get_subscription_count() and pub.publish(msg))
    assert rc == 0, err
    assert out == '- 6.0\n- 4.0\n---\n' * 2


def test_echo_timeout_without_topic_exits_1(run):
    rc, _, err = run('echo', 'joint_states', '--once', '--timeout', '1')
    assert rc == 1
    assert 'topic /vsa_arm/joint_states not found' in err


def test_pub_delivers_float64_multi_array(ros, run):
    probe = ros.probe()
    received = probe.listen('external_torque', Float64MultiArray)
    rc, out, err = run('pub', 'external_torque', 'std_msgs/msg/Float64MultiArray',
                       '{data: [0.5, 0.0]}')
    assert rc == 0, err
    assert 'acknowledged by 1 subscriber' in out
    assert ros.spin_until(lambda: received, WAIT)
    assert len(received) == 1 and list(received[0].data) == [0.5, 0.0]


def test_pub_delivers_joint_state(ros, run):
    decoupler = ros.add(StandInDecoupler)
    rc, _, err = run('pub', 'joint_setpoint', 'sensor_msgs/msg/JointState',
                     '{name: [elbow], position: [-0.3], velocity: [0]}')
    assert rc == 0, err
    assert ros.spin_until(lambda: decoupler.setpoints, WAIT)
    msg = decoupler.setpoints[0]
    assert (list(msg.name), list(msg.position), list(msg.velocity)) == \
        (['elbow'], [-0.3], [0.0])


def test_pub_to_a_best_effort_subscriber_delivers_and_says_it_cannot_confirm(ros, run):
    # The loop's own inputs subscribe best effort (ros_common.latest_value_qos).
    probe = ros.probe()
    received = []
    probe.create_subscription(JointState, 'motor_setpoint', received.append,
                              latest_value_qos())
    rc, out, err = run('pub', 'motor_setpoint', 'sensor_msgs/msg/JointState',
                       '{name: [shoulder_m1], position: [0.25]}')
    assert rc == 0, err
    assert 'acknowledged by 0 subscriber(s); 1 best-effort subscriber(s) cannot confirm' in out
    assert ros.spin_until(lambda: received, WAIT)
    assert list(received[0].position) == [0.25]


# --- status, nodes, topics --------------------------------------------------------

def test_status_shows_q_and_k_per_joint(ros, run):
    ros.add(StandInSim)
    probe = ros.probe()
    status = probe.publisher('decoupler/status', Float64MultiArray)
    rc, out, err = run('status', during=lambda: status.publish(float_array([6.0, 4.0], 'k')))
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:3] == ['joint', 'q', '[rad]']
    shoulder = lines[1].split()
    assert shoulder[0] == 'shoulder' and float(shoulder[1]) == 0.5
    assert float(shoulder[-1]) == 6.0
    elbow = lines[2].split()
    assert elbow[0] == 'elbow' and float(elbow[1]) == -0.25 and float(elbow[-1]) == 4.0
    assert 'decoupler/status: [6.0, 4.0]  (dims: k)' in lines
    assert 'missing' not in out


def test_status_without_suite_says_what_is_missing(run):
    rc, out, err = run('status', '--timeout', '1')
    assert rc == 1
    assert 'missing: /vsa_arm/joint_states: no publisher' in out
    assert 'missing: /vsa_arm/joint_stiffness: no publisher' in out
    assert 'vsa_arm_launch' in err


def test_nodes_and_topics(ros, run):
    ros.add(StandInDecoupler)
    ros.add(StandInSim)
    rc, out, _ = run('nodes', '--timeout', '20')   # bounds a failure only
    assert rc == 0
    names = out.splitlines()
    assert '/vsa_arm/decoupler' in names and '/vsa_arm/joint_sim' in names
    assert not any('_vsa_arm_cli' in n for n in names)
    rc, out, _ = run('topics', '--timeout', '20')
    assert rc == 0
    assert '/vsa_arm/joint_setpoint [sensor_msgs/msg/JointState]' in out.splitlines()
    assert '/vsa_arm/joint_stiffness [std_msgs/msg/Float64MultiArray]' in out.splitlines()


@pytest.mark.parametrize('verb', ['nodes', 'topics'])
def test_nodes_and_topics_say_so_when_the_graph_keeps_changing(ros, run, verb):
    decoupler = ros.add(StandInDecoupler)
    churn = []

    def change_the_graph():        # a publisher that comes and goes every 0.2 s
        now = time.monotonic()
        if not churn or now - churn[-1][1] >= 0.2:
            if churn and churn[-1][0] is not None:
                decoupler.destroy_publisher(churn[-1][0])
                churn.append((None, now))
            else:
                churn.append((decoupler.create_publisher(Float64MultiArray, 'churn', 10), now))
    rc, out, err = run(verb, '--timeout', '5', during=change_the_graph)
    assert rc == 1
    assert 'the list may be incomplete' in err
    assert ('/vsa_arm/decoupler' if verb == 'nodes' else '/vsa_arm/joint_setpoint') in out


def test_nodes_without_any_node_exits_1(run):
    rc, out, err = run('nodes', '--timeout', '1')
    assert (rc, out) == (1, '')
    assert 'no node found within 1.0 s (ROS_DOMAIN_ID=' in err


# --- as a process: ROS_DOMAIN_ID, exit codes, Ctrl-C ------------------------------

def cli_process(ros, *argv):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id), PYTHONUNBUFFERED='1')
    return subprocess.Popen([sys.executable, '-m', 'vsa_arm_bringup.cli', *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_process_honours_domain_and_exit_code(ros):
    ros.add(StandInDecoupler)
    proc = cli_process(ros, 'stiffness', 'shoulder=11.0')
    ros.spin_until(lambda: proc.poll() is not None, WAIT)
    out, err = proc.communicate(timeout=WAIT)
    assert proc.returncode == 1, err
    assert 'above the maximum' in err and 'Traceback' not in err


def test_ctrl_c_exits_cleanly(ros):
    proc = cli_process(ros, 'echo', 'nothing_here')
    try:
        ready, _, _ = select.select([proc.stderr], [], [], WAIT)
        assert ready, 'echo never reported that it is waiting'
        assert 'waiting for topic /vsa_arm/nothing_here' in proc.stderr.readline()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WAIT)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and out == ''
