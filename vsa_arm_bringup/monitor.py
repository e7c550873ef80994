"""The launcher's view of the suite's health: /diagnostics into a SuiteWatch (rclpy glue).

    watch = SuiteWatch(plant=['joint_sim'])
    DiagnosticsListener(node, watch, namespace='/vsa_arm')
    ...
    loop_text(watch)        # 'loop 499.8/500 Hz, 1.00x real time' for the status line

The listener takes every DiagnosticStatus on /diagnostics whose name is a
node of the namespace and hands it to the watch (vsa_arm_bringup.watch:
the decisions). Reports arrive a few per second, so they are handled on
arrival.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile

from vsa_arm_control.diagnostics import DIAGNOSTICS_TOPIC


class DiagnosticsListener:
    """Feeds ``watch`` with the /diagnostics reports of the nodes in ``namespace``."""

    def __init__(self, node, watch, namespace):
        self.watch = watch
        self.prefix = namespace.rstrip('/') + '/'
        self.subscription = node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                     self._on_array, QoSProfile(depth=50))

    def _on_array(self, msg):
        now = time.monotonic()
        for status in msg.status:
            if status.name.startswith(self.prefix):
                self.watch.update(now, status.name[len(self.prefix):], status.level[0],
                                  status.message, {kv.key: kv.value for kv in status.values})


def loop_text(watch):
    """The loop part of the status line: the plant's rate and real-time factor."""
    loop = watch.loop()
    if loop is None:
        return 'loop -'
    achieved, nominal, rtf = loop
    rtf_text = '' if rtf is None else f', {rtf:.2f}x real time'
    if nominal is None:                     # lockstep: as fast as it goes
        return f'lockstep {achieved or 0.0:.0f} steps/s{rtf_text}'
    return f'loop {achieved or 0.0:.1f}/{nominal:g} Hz{rtf_text}'
