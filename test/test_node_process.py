"""Pins vsa_arm_control.ros_common.spin_nodes, the main() of every node process: once its
nodes are built, what the process holds is frozen out of the cyclic garbage collector
(gc.freeze: a full collection then never walks the modules and nodes of the start, which
otherwise stalls every thread of the process with the GIL held), and SIGINT ends it
cleanly, the nodes destroyed, exit 0; a node holding hardware releases it
(``release_hardware``) before any node's teardown starts; a teardown that hangs in
native code (as Fast DDS can in destroy_node), where no Python handler runs, still
ends: at once on SIGTERM, and by itself after TEARDOWN_BOUND_S (SIGALRM). The same
bound holds vsa_arm_launch's own teardown: Ctrl-C again, or its bound, ends it."""

import contextlib
import os
import signal
import subprocess
import sys

from vsa_arm_bringup.testing import reserved_domain

PROBE = '''
import gc, os, signal
from rclpy.node import Node
from vsa_arm_control.ros_common import spin_nodes

class Probe(Node):
    def __init__(self, context=None):
        super().__init__('freeze_probe', context=context)
        self.timer = self.create_timer(0.01, self.report)

    def report(self):
        self.timer.cancel()
        print('frozen', gc.get_freeze_count(), flush=True)
        os.kill(os.getpid(), signal.SIGINT)

    def destroy_node(self):
        print('destroyed', flush=True)
        return super().destroy_node()

spin_nodes([Probe], [])
'''


def test_a_node_process_freezes_its_startup_heap_and_stops_on_sigint():
    done = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.split()
    frozen = int(lines[lines.index('frozen') + 1])
    assert frozen > 10000, done.stdout          # rclpy and the suite's modules: many more
    assert 'destroyed' in lines, done.stdout


HANGS = '''
import ctypes, os, signal, sys
from rclpy.node import Node
from vsa_arm_control import ros_common

ros_common.TEARDOWN_BOUND_S = int(sys.argv[1])
libc = ctypes.CDLL(None)
mutex = ctypes.create_string_buffer(64)        # all zero: PTHREAD_MUTEX_INITIALIZER

class Hangs(Node):
    def __init__(self, context=None):
        super().__init__('hang_probe', context=context)
        self.timer = self.create_timer(0.01, self.stop)

    def stop(self):
        self.timer.cancel()
        os.kill(os.getpid(), signal.SIGINT)

    def destroy_node(self):
        print('tearing down', flush=True)
        libc.pthread_mutex_lock(mutex)
        libc.pthread_mutex_lock(mutex)         # locked by this thread already: never returns
        return super().destroy_node()

class HoldsHardware(Node):          # after Hangs: its destroy_node is never reached
    def __init__(self, context=None):
        super().__init__('hardware_probe', context=context)

    def release_hardware(self):
        print('released', flush=True)

ros_common.spin_nodes([Hangs, HoldsHardware], [])
'''


def hung_teardown(bound_s):
    """A node process whose destroy_node hangs in native code, once it says so; and the
    lines it printed until then."""
    proc = subprocess.Popen([sys.executable, '-c', HANGS, str(bound_s)], stdout=subprocess.PIPE,
                            text=True)
    lines = []
    while not lines or lines[-1] not in ('tearing down', ''):
        lines.append(proc.stdout.readline().strip())
    if lines[-1] != 'tearing down':
        proc.kill()
        proc.wait()
    assert lines[-1] == 'tearing down', lines
    return proc, lines


def ended(proc, timeout):
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return 'still running'


def test_hardware_is_released_before_any_teardown_starts():
    proc, lines = hung_teardown(bound_s=120)
    proc.kill()
    proc.wait()
    assert lines == ['released', 'tearing down']


def test_a_hung_teardown_ends_at_once_on_sigterm():
    proc, _ = hung_teardown(bound_s=120)
    proc.send_signal(signal.SIGTERM)
    assert ended(proc, timeout=20) == -signal.SIGTERM


def test_a_hung_teardown_ends_by_itself_after_its_bound():
    proc, _ = hung_teardown(bound_s=1)
    assert ended(proc, timeout=30) == -signal.SIGALRM


LAUNCHER_HANGS = '''
import ctypes, sys
from vsa_arm_bringup import launch
from vsa_arm_control import ros_common

ros_common.TEARDOWN_BOUND_S = int(sys.argv[1])
libc = ctypes.CDLL(None)
mutex = ctypes.create_string_buffer(64)

def hangs(node):                   # the launcher's own node, destroyed last
    print('tearing down', flush=True)
    libc.pthread_mutex_lock(mutex)
    libc.pthread_mutex_lock(mutex)

launch.MonitorNode.destroy_node = hangs
sys.exit(launch.main(['--quiet', '--layout', 'single', '--duration', '0.5',
                      '--discovery-wait', '0']))
'''


@contextlib.contextmanager
def hung_launcher(bound_s):
    """vsa_arm_launch (the suite in its process, for 0.5 s, on a domain held until it
    ends) whose own node's teardown hangs in native code, once it says so."""
    with reserved_domain() as domain_id:
        proc = subprocess.Popen([sys.executable, '-c', LAUNCHER_HANGS, str(bound_s)],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                env={**os.environ, 'ROS_DOMAIN_ID': str(domain_id)})
        try:
            if not any(line.strip() == 'tearing down' for line in proc.stdout):
                proc.wait()
                raise AssertionError(f'the launcher ended ({proc.returncode}) before its '
                                     'teardown')
            yield proc
        finally:
            ended(proc, timeout=0)


def test_a_hung_launcher_teardown_ends_on_ctrl_c():
    with hung_launcher(bound_s=120) as proc:       # its --duration stop started it
        proc.send_signal(signal.SIGINT)
        assert ended(proc, timeout=20) == -signal.SIGINT


def test_a_hung_launcher_teardown_ends_by_itself_after_its_bound():
    with hung_launcher(bound_s=1) as proc:
        assert ended(proc, timeout=30) == -signal.SIGALRM
