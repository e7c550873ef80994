"""Pins vsa_arm_control.ros_common.spin_nodes, the main() of every node process: once its
nodes are built, what the process holds is frozen out of the cyclic garbage collector
(gc.freeze: a full collection then never walks the modules and nodes of the start, which
otherwise stalls every thread of the process with the GIL held), and SIGINT ends it
cleanly, the nodes destroyed, exit 0."""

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
