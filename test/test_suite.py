"""The suite's nodes, process layouts and lockstep parameters (vsa_arm_bringup.suite).

Pins: the default layout is a control process (decoupler, one PID per
motor) and a plant process, the plant last in start order; single is one
process of all six; per-node one each, the plant last; an unknown layout is
refused; lockstep gives the plant lockstep + publish_clock, the decoupler and
the PIDs the plant's time (time_source), any other node use_sim_time,
keeping each node's own parameters; a group's command
runs node_group with one --node per spec, the namespace remap and the
params files in order (hold on request); node_group refuses a malformed
entry and exits 0 without starting ROS when its hold is called off; a
process of the whole suite stopped by SIGINT once the arm is held exits 0
with no leak report of an extension module (its nodes are gone before the
interpreter ends); such a process maps no Fast DDS shared memory (localhost over
UDP only, the default) and a client with Fast DDS's own localhost transports
(VSA_ARM_TRANSPORT=shm: shared memory, as a ``ros2`` tool) reaches it. The
launcher's overrides file (``overrides_file``) wins over every earlier params
file, also over a nested group that two of them set (written nested itself).
"""

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from vsa_arm_bringup.node_group import node_classes
import rclpy
from rclpy.context import Context
from vsa_arm_bringup.suite import NodeSpec, SIM_TIME, group_command, lockstep, nested, \
    overrides_file, process_groups, suite
from vsa_arm_bringup.testing import reserved_domain
from vsa_arm_control.config import find_params_file
from vsa_arm_control.model import MOTORS


def names(groups):
    return {g: [s.name for s in specs] for g, specs in groups.items()}


def test_layouts():
    control = ['decoupler'] + [f'{m}_pid' for m in MOTORS] + ['estimator']
    two = process_groups()
    assert list(two) == ['control', 'plant']              # start order: the plant last
    assert names(two) == {'control': control, 'plant': ['joint_sim']}
    assert names(process_groups('single')) == {'suite': control + ['joint_sim']}
    per_node = process_groups('per-node')
    assert list(per_node) == control + ['joint_sim']
    assert all(len(specs) == 1 for specs in per_node.values())
    with pytest.raises(ValueError, match='layout must be one of two, single, per-node'):
        process_groups('three')


def test_lockstep_parameters():
    specs = {s.name: s.parameters for s in lockstep(suite())}
    assert specs['joint_sim'] == {'lockstep': True, 'publish_clock': True}
    assert specs['decoupler'] == {'time_source': 'joint_states'}
    assert specs['elbow_m2_pid'] == {'motor': 'elbow_m2', 'time_source': 'motor_states'}
    assert [s.parameters for s in suite()][0] == {}     # the originals are untouched
    assert lockstep([NodeSpec('other', 'm', 'C')])[0].parameters == SIM_TIME


def test_group_command():
    specs = process_groups()['control'][:2]
    argv = group_command(specs, '/arm', ['a.yaml', 'b.yaml'], hold=True)
    assert argv[:4] == [sys.executable, '-m', 'vsa_arm_bringup.node_group', '--hold']
    assert argv[4:8] == ['--node', 'decoupler=vsa_arm_control.decoupler_node:DecouplerNode',
                         '--node', 'shoulder_m1_pid=vsa_arm_control.motor_pid_node:MotorPidNode']
    assert argv[8:] == ['--ros-args', '-r', '__ns:=/arm', '--params-file', 'a.yaml',
                        '--params-file', 'b.yaml']
    assert '--hold' not in group_command(specs, '/arm', [])


def test_node_group_entries_and_a_called_off_hold():
    assert node_classes(['x=vsa_arm_bringup.suite:NodeSpec'])[0][0] == 'x'
    with pytest.raises(SystemExit, match='NAME=MODULE:CLASS'):
        node_classes(['decoupler'])
    argv = group_command(process_groups()['plant'], '/arm', [], hold=True)
    done = subprocess.run(argv, input=b'', capture_output=True, timeout=60)
    assert done.returncode == 0 and b'joint_sim' not in done.stderr   # no node ever started


@contextlib.contextmanager
def suite_process(**env):
    """The whole suite in one process (node_group) on a reserved domain, ``env`` on
    top (None: unset): (its Popen, its log file, the domain id); killed if a test
    leaves it running."""
    argv = group_command(suite(), '/vsa_arm', [str(find_params_file())])
    with reserved_domain() as domain_id, tempfile.TemporaryFile() as log:
        env = {k: v for k, v in dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **env).items()
               if v is not None}
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            yield proc, log, domain_id
        finally:
            if proc.poll() is None:
                proc.kill()


def test_a_stopped_suite_process_leaves_no_leak_report():
    with suite_process() as (proc, log, _):
        deadline = time.monotonic() + 60.0        # bounds a failure only
        while b'holding measured q' not in (log.seek(0) or log.read()):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        log.seek(0)
        text = log.read().decode(errors='replace')
    assert 'leaked' not in text, text[-2000:]


def test_a_suite_process_maps_no_shared_memory_and_a_shared_memory_client_reaches_it():
    with suite_process(ROS_AUTOMATIC_DISCOVERY_RANGE=None, FASTRTPS_DEFAULT_PROFILES_FILE=None,
                       VSA_ARM_TRANSPORT=None) as (proc, _, domain_id):     # as a user's shell
        env = {k: v for k, v in os.environ.items() if k != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
        env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   VSA_ARM_TRANSPORT='shm')
        client = subprocess.run([sys.executable, '-c', SHM_CLIENT], env=env,
                                capture_output=True, text=True, timeout=120)
        assert client.returncode == 0, client.stderr[-2000:]
        assert client.stdout.split() == ['reached', 'shared-memory']
        with open(f'/proc/{proc.pid}/maps') as f:
            mapped = f.read()
        assert '/dev/shm/fastrtps' not in mapped
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0


SHM_CLIENT = """
from vsa_arm_bringup.client import ArmClient
with ArmClient(timeout=60.0) as arm:
    arm.wait_until_ready()
    print('reached' if arm.positions() is not None else 'not reached')
    print('shared-memory' if '/dev/shm/fastrtps' in open('/proc/self/maps').read() else 'udp')
"""


def test_overrides_nest_dotted_names_and_refuse_a_clash():
    assert nested({'bus.port': 1, 'bus.channel': 'c', 'rate': 2.0}) == \
        {'bus': {'port': 1, 'channel': 'c'}, 'rate': 2.0}
    with pytest.raises(ValueError, match='also a group'):
        nested({'bus.port': 1, 'bus': 2})
    inner = {'x': 1}
    assert nested({'a': inner, 'a.y': 2}) == {'a': {'x': 1, 'y': 2}}
    assert inner == {'x': 1}                     # the caller's dict is left alone


def test_the_overrides_file_wins_over_two_earlier_nested_files(tmp_path):
    files = []
    for i in (1, 2):
        files.append(tmp_path / f'f{i}.yaml')
        files[-1].write_text(f'/vsa_arm/n:\n  ros__parameters:\n    bus: {{port: {i}}}\n')
    files.append(overrides_file({'n': {'bus.port': 3}}, '/vsa_arm'))
    context = Context()
    rclpy.init(args=['--ros-args', '-r', '__ns:=/vsa_arm',
                     *(a for f in files for a in ('--params-file', str(f)))], context=context)
    try:
        node = rclpy.create_node('n', context=context)
        assert node.declare_parameter('bus.port', 0).value == 3
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        os.unlink(files[-1])
