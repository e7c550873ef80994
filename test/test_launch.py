"""vsa_arm_launch as processes, and ``vsa_arm nodes/topics`` against it under load.

Pins:
- an empty ROS_AUTOMATIC_DISCOVERY_RANGE reaches every node as localhost-only
  discovery over UDP only (SYSTEM_DEFAULT with the package's Fast DDS profile;
  not rcl's '' = subnet-wide multicast discovery), and no node process maps
  Fast DDS shared memory;
- ``vsa_arm nodes`` / ``topics``, run while a busy loop competes with the suite
  for the CPU, list all 7 nodes and the suite's topics, or say on stderr that
  the list may be incomplete and exit 1; never an incomplete list with exit 0;
- a second launcher on the same domain and namespace refuses to start, says
  why and how to pick another domain or namespace, and leaves the first one
  running; one next to a suite that no launcher runs (nodes in this process)
  refuses too, naming the nodes it saw; another namespace starts;
- the default layout is two processes, control (decoupler and the PIDs) and
  plant (joint_sim);
- a process that dies is named with its signal and its nodes, and the suite
  stops with exit 1;
- the stall hook applies the same policy (restart, or stop with exit 1);
- the launcher's SIGINT/SIGTERM handler raises Stop at once until callbacks
  run, then only at its check between spins; a second signal at once.
The launched suite is shared by the tests of this module; the last one kills
a node of it.
"""

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from procfs import children, proc_file
from vsa_arm_bringup.client import ArmClient
from vsa_arm_bringup.suite import NodeSpec, process_groups, suite
from vsa_arm_bringup.supervise import ProcessSuite, Stop, StopSignals
from vsa_arm_bringup.testing import reserved_domain
from vsa_arm_control.config import find_params_file
from vsa_arm_control.decoupler_node import DecouplerNode

WAIT = 60.0    # s, bounds a failure only
SUITE_NODES = sorted([f'/vsa_arm/{s.name}' for s in suite()] + ['/vsa_arm/vsa_arm_launch'])
SUITE_TOPICS = ['/vsa_arm/joint_setpoint', '/vsa_arm/joint_states', '/vsa_arm/motor_command',
                '/vsa_arm/motor_setpoint', '/vsa_arm/motor_states']
BUSY_LOOP = 'while True: pass'


def launcher(env, *args, **kwargs):
    return subprocess.Popen([sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet', *args],
                            env=env, stdout=subprocess.DEVNULL, text=True, **kwargs)


@pytest.fixture(scope='module')
def launched():
    """A suite started by vsa_arm_launch with ROS_AUTOMATIC_DISCOVERY_RANGE='' and a
    client that has seen all its nodes: (launcher, env, client, stderr file)."""
    with contextlib.ExitStack() as stack:
        domain_id = stack.enter_context(reserved_domain())
        env = {k: v for k, v in os.environ.items()                  # as a user's shell
               if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'VSA_ARM_TRANSPORT')}
        env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='')
        log = stack.enter_context(tempfile.TemporaryFile('w+'))
        proc = launcher(env, '--discovery-wait', '0', stderr=log)   # the domain is fresh
        try:
            arm = stack.enter_context(ArmClient(domain_id=domain_id, timeout=WAIT))
            assert arm.spin_until(lambda: set(SUITE_NODES) <= set(arm.node_names())), \
                f'suite not up; seen {arm.node_names()}'
            yield proc, env, arm, log
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_an_empty_discovery_range_reaches_every_node_as_localhost_over_udp(launched):
    proc, _env, _arm, _log = launched
    nodes = children(proc.pid)
    assert len(nodes) == len(process_groups()) == 2
    for pid in nodes:
        environ = proc_file(pid, 'environ')
        assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT' in environ
        profile = [e for e in environ if e.startswith('FASTRTPS_DEFAULT_PROFILES_FILE=')]
        assert profile and profile[0].endswith('/fastdds_localhost_udp.xml'), profile
        with open(f'/proc/{pid}/maps') as f:
            assert '/dev/shm/fastrtps' not in f.read()


def test_the_default_layout_is_a_control_and_a_plant_process(launched):
    proc, _env, _arm, _log = launched
    node_args = {tuple(a.split('=')[0] for a in proc_file(pid, 'cmdline') if '=vsa_arm_' in a)
                 for pid in children(proc.pid)}
    assert node_args == {tuple(s.name for s in suite()[:-1]), ('joint_sim',)}


def test_nodes_and_topics_are_complete_under_cpu_load(launched):
    _proc, env, _arm, _log = launched
    busy = subprocess.Popen([sys.executable, '-c', BUSY_LOOP])
    try:
        cli = [sys.executable, '-m', 'vsa_arm_bringup.cli']
        verbs = ('nodes', 'nodes', 'topics')
        runs = [subprocess.Popen([*cli, verb, '--timeout', '40'], env=env, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                for verb in verbs]
        results = [(*run.communicate(timeout=120), run.returncode) for run in runs]
    finally:
        busy.kill()
        busy.wait()
    complete = 0
    for (out, err, rc), verb in zip(results, verbs):
        if rc != 0:
            assert 'may be incomplete' in err, err
            continue
        complete += 1
        if verb == 'nodes':
            assert out.split() == SUITE_NODES, err
        else:
            listed = [line.split()[0] for line in out.splitlines()]
            assert set(SUITE_TOPICS) <= set(listed), err
    assert complete >= 1, results


def test_a_second_launcher_on_the_same_domain_and_namespace_refuses(launched):
    proc, env, arm, _log = launched
    second = subprocess.run([sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet'],
                            env=env, capture_output=True, text=True, timeout=WAIT)
    assert second.returncode == 1
    assert (f'already runs in namespace /vsa_arm on ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}'
            in second.stderr)
    assert '--domain-id N or ROS_DOMAIN_ID=N' in second.stderr
    assert '--namespace' in second.stderr
    assert proc.poll() is None
    assert '/vsa_arm/decoupler' in arm.node_names()


def test_a_launcher_in_another_namespace_starts(launched):
    _proc, env, _arm, _log = launched
    other = subprocess.run([sys.executable, '-m', 'vsa_arm_bringup.launch', '--quiet',
                            '--namespace', '/other_arm', '--single-process', '--duration', '1'],
                           env=env, capture_output=True, text=True, timeout=WAIT)
    assert other.returncode == 0, other.stderr[-2000:]
    assert f'{len(suite())} nodes in /other_arm (one process)' in other.stderr


def test_a_launcher_next_to_nodes_of_a_suite_names_them(ros):
    ros.add(DecouplerNode, namespace='/vsa_arm')
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id))
    # The wait ends at the first suite node seen: a generous bound costs nothing.
    proc = launcher(env, '--discovery-wait', str(WAIT / 2), stderr=subprocess.PIPE)
    try:
        _out, err = proc.communicate(timeout=WAIT)
    finally:
        proc.kill()
    assert proc.returncode == 1
    assert 'nodes of it are up: /vsa_arm/decoupler' in err
    assert f'{len(suite())} nodes in' not in err    # it never started its own


def test_the_stop_signal_waits_for_the_check_once_callbacks_run():
    signals = StopSignals()
    with pytest.raises(Stop, match='SIGTERM'):
        signals(signal.SIGTERM, None)           # starting up: at once
    signals = StopSignals()
    signals.defer = True
    signals(signal.SIGINT, None)                # inside a callback, say: nothing yet
    with pytest.raises(Stop, match='SIGINT'):
        signals.check()                         # between spins
    with pytest.raises(Stop, match='SIGTERM'):
        signals(signal.SIGTERM, None)           # a second one: at once


def test_the_stall_hook_restarts_or_stops_by_policy(capsys):
    spec = NodeSpec('shoulder_m1_pid', 'vsa_arm_control.motor_pid_node', 'MotorPidNode',
                    {'motor': 'shoulder_m1'})
    running = ProcessSuite({spec.name: [spec]}, '/stall_test', str(find_params_file()),
                           on_exit='restart', max_restarts=1, stop_timeout=5.0)
    try:
        running.start()
        first = running.procs[spec.name]
        assert running.stalled(spec.name, 'no motor_states for 0.1 s') is None
        assert first.poll() is not None and running.procs[spec.name] is not first
        assert running.procs[spec.name].poll() is None
        assert running.stalled(spec.name, 'no motor_states for 0.1 s') == 1
    finally:
        running.stop()
    err = capsys.readouterr().err
    assert 'shoulder_m1_pid stalled: no motor_states for 0.1 s; restart 1/1' in err
    assert 'shoulder_m1_pid stalled: no motor_states for 0.1 s; stopping the suite' in err


def test_the_launcher_names_a_process_that_died_and_stops(launched):
    proc, _env, _arm, log = launched
    victim = next(pid for pid in children(proc.pid) if any(
        a.startswith('shoulder_m1_pid=') for a in proc_file(pid, 'cmdline')))
    others = [pid for pid in children(proc.pid) if pid != victim]
    os.kill(victim, signal.SIGKILL)
    assert proc.wait(timeout=WAIT) == 1
    log.seek(0)
    assert ('process control (decoupler, shoulder_m1_pid, shoulder_m2_pid, elbow_m1_pid, '
            'elbow_m2_pid, estimator) was killed by SIGKILL; stopping the suite') in log.read()
    end = time.monotonic() + 10.0
    while time.monotonic() < end and any(os.path.exists(f'/proc/{p}') for p in others):
        time.sleep(0.05)
    assert not [p for p in others if os.path.exists(f'/proc/{p}')]
