"""Pins the rosbag2 recordings (vsa_arm_bringup.recording, ``--record``, ``vsa_arm bag``).

* float_array_cdr's bytes read back in rclpy and rosbags as the message given;
* a BagWriter bag (MCAP and sqlite3) opens with rosbags and gives back every
  message with its stamp and values;
* a headless scenario recorded to its end holds one joint_states and one
  /clock per plant step;
* ended by SIGTERM, ``vsa_arm scenario --record`` (headless and --ros, the
  latter's lockstep stamps are plant steps) exits 143 and leaves a bag that
  opens, whose joint_states are every step from the first to the last; its
  SIGTERM gets through a node's ``except Exception`` (a malformed-message check);
* BagRecorder: ``close()`` records every message waiting in its subscriptions
  (a backlog on 25 topics, nothing spun); ``on_subscribed`` hears of each new
  subscription; ``summary()`` counts the bag and names the expected nodes it
  has not discovered; the suite's inputs (``inputs``) are subscribed from the
  start, so a publisher that lives for one message (a ``vsa_arm`` command) is
  recorded with no discovery look in between, and a setpoint still needs the
  decoupler (the recorder alone is refused);
* ``vsa_arm_launch --record`` says when it starts recording a topic (the
  launcher discovers each process on its own, up to seconds apart); ended by
  SIGTERM it leaves a bag that opens and holds the loop's topics, and every
  joint_states a test subscriber got from that point to the stop; it reports
  the bag's size, and no callback exception;
* ``vsa_arm bag info`` names topics and counts, ``bag plot`` writes a PNG.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from vsa_arm_bringup import cli
from vsa_arm_bringup.client import ArmClient, ArmError
from vsa_arm_bringup.recording import BagRecorder, BagWriter, float_array_cdr, suite_inputs, \
    typestore
from vsa_arm_bringup.scenarios import impact_load
from vsa_arm_bringup.scenarios.runner import run_scenario
from vsa_arm_bringup.testing import reserved_domain
from vsa_arm_control.decoupler import STATUS_FIELDS
from vsa_arm_control.rates import LOOP_RATE_HZ
from vsa_arm_control.wire import JointStateEncoder

WAIT = 120.0          # s, bounds a failure only
STEP_NS = round(1e9 / LOOP_RATE_HZ)


def read_bag(path):
    """{topic: [(receive stamp ns, message)]} of a rosbag2 directory."""
    out = {}
    with AnyReader([Path(path)], default_typestore=typestore()) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def header_stamps(messages):
    """Header stamps [ns] of [(receive stamp, message)] or of [message]."""
    return np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                     for m in (x[1] if isinstance(x, tuple) else x for x in messages)],
                    dtype=np.int64)


@pytest.mark.parametrize('data,dims', [([], ()), ([1.5, -2.0, 3e-9], ()),
                                       ([1.0, 2.0], (('joints', 2, 2),)),
                                       ([0.0] * 5, (('joints:a,b', 2, 4), ('x,y', 2, 2)))])
def test_float_array_cdr_reads_back_in_rclpy_and_rosbags(data, dims):
    msg = Float64MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=s) for lb, n, s in dims]
    raw = float_array_cdr(data, dims)
    assert deserialize_message(raw, Float64MultiArray) == msg
    ours = typestore().deserialize_cdr(raw, 'std_msgs/msg/Float64MultiArray')
    assert list(ours.data) == data
    assert [(d.label, d.size, d.stride) for d in ours.layout.dim] == list(dims)
    # rclpy's bytes differ only in padding (arbitrary bytes there) and trailing padding
    theirs = serialize_message(msg)
    assert len(theirs) - len(raw) in (0, 4)
    assert deserialize_message(theirs, Float64MultiArray) == msg


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_writer_round_trip(tmp_path, storage):
    path = tmp_path / 'bag'
    enc = JointStateEncoder(('shoulder', 'elbow'))
    with BagWriter(path, storage) as bag:
        for i in range(50):
            bag.write('/vsa_arm/joint_states', 'sensor_msgs/msg/JointState', i * STEP_NS,
                      enc.encode(0, i * STEP_NS, (0.1 * i, -0.1 * i), (1.0, 2.0), (0.0, 0.5)))
            bag.write('/vsa_arm/joint_stiffness', 'std_msgs/msg/Float64MultiArray',
                      i * STEP_NS, float_array_cdr([4.0 + i, 5.0]))
    topics = read_bag(path)
    js = topics['/vsa_arm/joint_states']
    assert [s for s, _ in js] == [i * STEP_NS for i in range(50)]
    assert list(js[7][1].position) == pytest.approx([0.7, -0.7])
    assert list(js[7][1].name) == ['shoulder', 'elbow']
    assert [list(m.data) for _, m in topics['/vsa_arm/joint_stiffness']][3] == [7.0, 5.0]


def test_headless_recording_holds_every_step(tmp_path):
    runs = impact_load.runs(quick=True)
    (result,) = run_scenario(impact_load, runs=runs, record=str(tmp_path), progress=False)
    topics = read_bag(tmp_path / 'impact_load_01')
    steps = int(round(runs[0].total_time * LOOP_RATE_HZ))
    for topic in ('/vsa_arm/joint_states', '/clock', '/vsa_arm/spring_tension'):
        assert len(topics[topic]) == steps
    stamps = header_stamps(topics['/vsa_arm/joint_states'])
    assert np.all(np.diff(stamps) == STEP_NS) and stamps[0] == STEP_NS
    payload = topics['/vsa_arm/payload']
    assert len(payload) == 1 and list(payload[0][1].data) == [0.5, 0.0]
    status = topics['/vsa_arm/decoupler/status'][-1][1]      # as decoupler_node lays it out
    assert [d.label for d in status.layout.dim] == ['joints:shoulder,elbow',
                                                    ','.join(STATUS_FIELDS)]
    assert len(status.data) == 2 * len(STATUS_FIELDS)
    assert status.data[STATUS_FIELDS.index('stiffness_effective')] == \
        pytest.approx(result.trace.stiffness_used[-1, 0])


def test_recorder_close_records_every_waiting_message(ros, tmp_path):
    # A backlog on many topics: a spin of the executor runs one topic's event.
    names = [f'/vsa_arm/chatter{k}' for k in range(25)]
    sender = ros.add(Node, node_name='sender', namespace='/vsa_arm')
    pubs = [sender.create_publisher(Float64MultiArray, name, 100) for name in names]
    subscribed = []
    recorder = BagRecorder(ros.add(Node, node_name='recorder'), tmp_path / 'bag',
                           topics=names, discover_period=0.05,
                           on_subscribed=lambda topics, t: subscribed.append((topics, t)))
    try:
        assert ros.spin_until(lambda: len(recorder.subscriptions) == len(names))
        for pub in pubs:
            ros.wait_for_subscribers(pub)
        for i in range(8):                  # nothing spins from here to close()
            for pub in pubs:
                pub.publish(Float64MultiArray(data=[float(i)]))
    finally:
        recorder.close()
    assert sorted(t for topics, _ in subscribed for t in topics) == sorted(names)
    assert all(seconds >= 0.0 for _, seconds in subscribed)
    bag = read_bag(tmp_path / 'bag')
    assert {t: [m.data[0] for _, m in bag.get(t, [])] for t in names} == \
        {t: list(range(8)) for t in names}
    assert recorder.summary(['/vsa_arm/sender', '/vsa_arm/nobody']) == \
        f'{tmp_path / "bag"}: 200 messages on 25 topics; not discovered, so not ' \
        'recorded: /vsa_arm/nobody'


def test_the_suites_inputs_are_recorded_from_a_publisher_that_lives_a_moment(ros, tmp_path):
    inputs = suite_inputs('/vsa_arm')
    assert '/vsa_arm/joint_setpoint' in inputs and '/vsa_arm/stiffness_setpoint' in inputs
    recorder = BagRecorder(ros.add(Node, node_name='recorder'), tmp_path / 'bag',
                           discover_period=0.0, inputs=inputs)     # no discovery looks
    try:
        cli = ros.add(Node, node_name='cli', namespace='/vsa_arm')
        pub = cli.create_publisher(JointState, 'joint_setpoint', 10)
        ros.wait_for_subscribers(pub)
        pub.publish(JointState(name=['shoulder'], position=[0.5]))
        assert ros.spin_until(lambda: pub.wait_for_all_acked(Duration(seconds=0.1)))
        cli.destroy_publisher(pub)
    finally:
        recorder.close()
    bag = read_bag(tmp_path / 'bag')
    assert [list(m.position) for _, m in bag['/vsa_arm/joint_setpoint']] == [[0.5]]
    assert '/vsa_arm/payload' not in bag                 # subscribed, nothing came


def test_an_input_from_a_best_effort_publisher_is_recorded_once_it_shows(ros, tmp_path):
    got = []
    recorder = BagRecorder(ros.add(Node, node_name='recorder'), tmp_path / 'bag',
                           discover_period=0.05, inputs=suite_inputs('/vsa_arm'),
                           on_message=lambda topic, raw, stamp: got.append(topic))
    try:
        sender = ros.add(Node, node_name='sender', namespace='/vsa_arm')
        pub = sender.create_publisher(Float64MultiArray, 'external_torque',
                                      qos_profile_sensor_data)
        assert ros.spin_until(lambda: pub.get_subscription_count() == 1)   # re-subscribed
        for i in range(3):
            pub.publish(Float64MultiArray(data=[float(i), 0.0]))
        assert ros.spin_until(lambda: len(got) >= 3)
    finally:
        recorder.close()
    bag = read_bag(tmp_path / 'bag')
    assert [m.data[0] for _, m in bag['/vsa_arm/external_torque']] == [0.0, 1.0, 2.0]


def test_a_setpoint_needs_the_decoupler_not_only_a_recorder(ros, tmp_path):
    recorder = BagRecorder(ros.add(Node, node_name='recorder'), tmp_path / 'bag',
                           discover_period=0.0, inputs=suite_inputs('/vsa_arm'))
    try:
        with pytest.raises(ArmError, match='decoupler is not subscribed'):
            ros.client.send_setpoint(shoulder=0.5, timeout=1.0)
    finally:
        recorder.close()


def recorded_bytes(path):
    files = list(Path(path).glob('*/*.mcap')) + list(Path(path).glob('*.mcap'))
    return max((f.stat().st_size for f in files), default=0)


def wait_for_bytes(proc, path, size, timeout=WAIT, pause=time.sleep):
    """Until a file under ``path`` holds ``size`` bytes (the writer flushed a chunk);
    ``pause(s)`` between looks."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        if recorded_bytes(path) >= size:
            return
        pause(0.05)
    raise AssertionError(f'nothing recorded under {path} within {timeout} s')


def terminate(proc, timeout=WAIT):
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode


@pytest.mark.parametrize('mode', [[], ['--ros']], ids=['headless', 'ros'])
def test_scenario_recording_survives_sigterm(tmp_path, mode):
    bags = tmp_path / 'bags'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'vsa_arm_bringup.cli', 'scenario', 'stiffness_staircase',
         '--record', str(bags), '-o', str(tmp_path / 'out'), *mode],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_bytes(proc, bags, 1 << 20)
    finally:
        code = terminate(proc)
    assert code == 143, proc.stderr.read()[-3000:]
    assert not (tmp_path / 'out').exists()          # no results of a run cut short
    topics = read_bag(bags / 'stiffness_staircase_01')
    stamps = np.unique(header_stamps(topics['/vsa_arm/joint_states']))
    assert len(stamps) > 500
    assert np.all(np.diff(stamps) == STEP_NS)       # every step, first to last


class Lines:
    """The lines of a text stream, read by a thread as they come."""

    def __init__(self, stream):
        self.lines = []
        self._thread = threading.Thread(target=lambda: self.lines.extend(stream), daemon=True)
        self._thread.start()

    def find(self, *parts):
        return next((line for line in list(self.lines) if all(p in line for p in parts)), None)

    def text(self):
        self._thread.join(WAIT)
        return ''.join(self.lines)


def test_a_sigterm_during_a_malformed_message_check_still_ends_the_scenario(monkeypatch):
    # The nodes turn any Exception of a deserialization into a refusal and go on
    # (ros_common.read_float_array); the scenario's SIGTERM must get through one.
    from vsa_arm_bringup.cli import scenario as scenario_cli
    from vsa_arm_control.ros_common import read_float_array
    monkeypatch.setattr(scenario_cli, '_TERMINATED', [])
    previous = signal.signal(signal.SIGTERM, scenario_cli._on_sigterm)
    try:
        with pytest.raises(scenario_cli.Terminated):
            monkeypatch.setattr('vsa_arm_control.ros_common.deserialize_message',
                                lambda raw, cls: os.kill(os.getpid(), signal.SIGTERM))
            read_float_array(b'')
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert scenario_cli._TERMINATED == [True]


def test_launcher_recording_survives_sigterm(tmp_path):
    bag = tmp_path / 'suite'
    with reserved_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        proc = subprocess.Popen(
            [sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet', '--discovery-wait', '0',
             '--record', str(bag)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        log = Lines(proc.stderr)
        try:
            with ArmClient(domain_id=domain, timeout=WAIT) as arm:
                seen = arm.stream('joint_states', JointState, keep=100_000)   # the reference
                arm.wait_until_ready()
                # The launcher discovers the plant process on its own, up to seconds after
                # this client has: from its word on, it records joint_states.
                assert arm.spin_until(lambda: log.find('] recording /', '/vsa_arm/joint_states'))
                start = len(seen)
                assert arm.spin_until(lambda: len(seen) >= start + 1000)      # 2 s of steps
                wait_for_bytes(proc, bag, recorded_bytes(bag) + (1 << 20), pause=arm.spin_for)
                reference = header_stamps(seen)
        finally:
            stopped = time.time_ns()
            code = terminate(proc)
    stderr = log.text()
    assert code == 0, stderr[-3000:]
    topics = read_bag(bag)
    for name in ('joint_states', 'motor_states', 'motor_command', 'motor_setpoint',
                 'decoupler/status', 'joint_stiffness', 'spring_tension'):
        assert topics.get(f'/vsa_arm/{name}'), f'{name} not recorded: {sorted(topics)}'
    summary = log.find(f'{bag}: ', ' messages on ')
    assert summary and 'not discovered' not in summary, stderr[-3000:]
    assert 'Exception in' not in stderr, stderr[-3000:]
    # Every state this client got, from the bag's first to 0.5 s before the stop, is in
    # the bag or counted as lost by DDS (a recorder that falls behind its reliable
    # writers' history of 10 samples under load): nothing goes missing unsaid.
    recorded = header_stamps(topics['/vsa_arm/joint_states'])
    window = reference[(reference >= recorded[0]) & (reference < stopped - 500_000_000)]
    assert len(window) > 200
    missing = window[~np.isin(window, recorded)]
    lost = re.search(r'lost by DDS: .*/vsa_arm/joint_states (\d+)', summary)
    assert len(missing) <= (int(lost.group(1)) if lost else 0), \
        f'{len(missing)} of {len(window)} joint_states not in the bag: {summary}'


def test_bag_info_and_plot(tmp_path, capsys):
    run_scenario(impact_load, runs=impact_load.runs(quick=True), record=str(tmp_path),
                 progress=False)
    bag = str(tmp_path / 'impact_load_01')
    assert cli.main(['bag', 'info', bag]) == 0
    out = capsys.readouterr().out
    steps = int(round(impact_load.runs(quick=True)[0].total_time * LOOP_RATE_HZ))
    assert 'Storage id:        mcap' in out
    assert '/vsa_arm/joint_states' in out and f'Count: {steps} ' in out
    png = tmp_path / 'q.png'
    assert cli.main(['bag', 'plot', bag, 'joint_states', '--field', 'position',
                     '-o', str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert f'{steps} messages, 2 series' in capsys.readouterr().out
    assert cli.main(['bag', 'plot', bag, 'joint_states', '--field', 'nope']) == 2
    assert cli.main(['bag', 'info', str(tmp_path)]) == 1            # not a bag
