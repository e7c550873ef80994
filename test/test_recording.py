"""Pins the rosbag2 recordings (vsa_arm_bringup.recording, ``--record``, ``vsa_arm bag``).

* float_array_cdr's bytes read back in rclpy and rosbags as the message given;
* a BagWriter bag (MCAP and sqlite3) opens with rosbags and gives back every
  message with its stamp and values;
* a headless scenario recorded to its end holds one joint_states and one
  /clock per plant step;
* ended by SIGTERM, ``vsa_arm scenario --record`` (headless and --ros, the
  latter's lockstep stamps are plant steps) exits 143 and leaves a bag that
  opens, whose joint_states are every step from the first to the last;
* ``vsa_arm_launch --record`` ended by SIGTERM leaves a bag that opens, holds
  the loop's topics and joint_states without a gap up to the stop;
* ``vsa_arm bag info`` names topics and counts, ``bag plot`` writes a PNG.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from vsa_arm_bringup import cli
from vsa_arm_bringup.client import ArmClient
from vsa_arm_bringup.recording import BagWriter, float_array_cdr, typestore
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
    return np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                     for _, m in messages], dtype=np.int64)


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


def recorded_bytes(path):
    files = list(Path(path).glob('*/*.mcap')) + list(Path(path).glob('*.mcap'))
    return max((f.stat().st_size for f in files), default=0)


def wait_for_bytes(proc, path, size, timeout=WAIT):
    """Until a file under ``path`` holds ``size`` bytes (the writer flushed a chunk)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        if recorded_bytes(path) >= size:
            return
        time.sleep(0.05)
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


def test_launcher_recording_survives_sigterm(tmp_path):
    bag = tmp_path / 'suite'
    with reserved_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        proc = subprocess.Popen(
            [sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet', '--discovery-wait', '0',
             '--record', str(bag)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        try:
            with ArmClient(domain_id=domain, timeout=WAIT) as arm:   # every node is up
                arm.wait_until_ready()
                assert arm.spin_until(arm.decoupler_status)
                wait_for_bytes(proc, bag, recorded_bytes(bag) + (1 << 20))
        finally:
            stopped = time.time_ns()
            code = terminate(proc)
    assert code == 0, proc.stderr.read()[-3000:]
    topics = read_bag(bag)
    for name in ('joint_states', 'motor_states', 'motor_command', 'motor_setpoint',
                 'decoupler/status', 'joint_stiffness', 'spring_tension'):
        assert topics.get(f'/vsa_arm/{name}'), f'{name} not recorded: {sorted(topics)}'
    received = np.array([s for s, _ in topics['/vsa_arm/joint_states']])
    assert len(received) > 200
    assert np.max(np.diff(received)) < 0.5e9                # no gap while recording
    assert stopped - received[-1] < 1.0e9                   # ... up to the stop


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
