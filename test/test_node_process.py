"""Pins vsa_arm_control.ros_common.spin_nodes, the main() of every node process: once its
nodes are built, what the process holds is frozen out of the cyclic garbage collector
(gc.freeze: a full collection then never walks the modules and nodes of the start, which
otherwise stalls every thread of the process with the GIL held), and SIGINT ends it
cleanly, the nodes destroyed, exit 0; a teardown that hangs in native code (as Fast
DDS can in destroy_node), where no Python handler runs, still ends: at once on SIGTERM,
and by itself after TEARDOWN_BOUND_S (SIGALRM)."""

import signal
import subprocess
import sys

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

ros_common.spin_nodes([Hangs], [])
'''


def hung_teardown(bound_s):
    """A node process whose destroy_node hangs in native code, once it says so."""
    proc = subprocess.Popen([sys.executable, '-c', HANGS, str(bound_s)], stdout=subprocess.PIPE,
                            text=True)
    line = proc.stdout.readline().strip()
    if line != 'tearing down':
        proc.kill()
        proc.wait()
    assert line == 'tearing down'
    return proc


def ended(proc, timeout):
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return 'still running'


def test_a_hung_teardown_ends_at_once_on_sigterm():
    proc = hung_teardown(bound_s=120)
    proc.send_signal(signal.SIGTERM)
    assert ended(proc, timeout=20) == -signal.SIGTERM


def test_a_hung_teardown_ends_by_itself_after_its_bound():
    proc = hung_teardown(bound_s=1)
    assert ended(proc, timeout=30) == -signal.SIGALRM
